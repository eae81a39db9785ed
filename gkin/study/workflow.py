"""Workflows: a study as one TOML file, expanded into a table of runs.

```toml
[sweep]
name = "quick"
store = "out/quick.zarr"     # relative to the current directory; any fsspec URL works
seeds = [1, 2]               # or: replicas = 2  (seeds 1 … replicas)

[simulation]                 # the base run configuration: the keys of a `gkin run` file
base = "../configs/small.toml"   # optional, relative to this workflow
[simulation.compression]
axial_strain = 0.04

# or several base configurations, each expanded the same way (grid, zip, seeds), named:
# [[simulation]]
# name = "tab1"
# base = "../configs/pfc2d_tab1.toml"
# replicas = 3               # this simulation's replicas: seeds seed, seed + 1, seed + 2 (its own
#                            # configured seed; instead of [sweep] seeds / replicas): an ensemble
# [[simulation]]
# name = "tab2-polygons"
# base = "../configs/cd_tab2_polygons.toml"

[grid]                       # every combination of the listed values
"contact.friction" = [0.3, 0.5]

[zip]                        # values taken together (all lists of one length)
"sample.n_grains" = [200, 400]
"compression.velocity" = [0.05, 0.02]

[branches]                   # child runs from frames of every main run
at_strain = [0.02]           # axial strains of the parent frames (multiples of frame_every)
conditions = ["blocked", "bonded"]
increment = 0.01
of = ["tab1"]                # only from the main runs of these named simulations (default: all)

[analysis]                   # which analyses to evaluate after each run (default: all)
plugins = []                 # plugin names; [] or absent = every registered one
modules = []                 # extra plugin modules to load by import name

[cluster]                    # optional: default a LocalCluster on this machine
address = "tcp://host:8786"  # an existing dask scheduler
workers = 2                  # local workers (default: one per core)
threads_per_worker = 1       # Taichi threads per run
```

Each run's id is the hash of its resolved physics parameters (:meth:`RunConfig.run_id`), so a
run that appears twice, or in two workflows, is computed once.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gkin.core import config as config_mod
from gkin.core.config import ROTATION_CONDITIONS, ConfigError, RunConfig, _spec

CLUSTER_KINDS = ("local", "slurm", "pbs", "subprocess")
_BATCH_KEYS = (  # the keys of a batch kind only
    *("cores", "processes", "memory", "walltime", "queue", "account"),
    *("jobs", "min_jobs", "max_jobs", "prologue", "interface", "local_directory"),
)
_TOP = {"sweep", "simulation", "grid", "zip", "branches", "analysis", "cluster", "report"}


@dataclass(frozen=True)
class RunSpec:
    """One row of the run table."""

    run_id: str
    cfg: RunConfig
    varying: dict[str, Any]
    parent: str | None = None  # run id of the parent (branches)

    @property
    def kind(self) -> str:
        return "branch" if self.parent else "main"


@dataclass(frozen=True)
class Sweep:
    """``[sweep]``: the study's name and store, and the seeds of every simulation's runs."""

    name: str | None = _spec(None, "the study's name (default: the workflow file's name)")
    store: str | None = _spec(
        None, "where the runs go: relative to the current directory, or any fsspec URL (default: out/<name>.zarr)"
    )
    seeds: tuple[int, ...] | None = _spec(None, "the seeds of every simulation's runs", ge=0, nonempty=True)
    replicas: int | None = _spec(None, "or this many replicas: seeds 1 … replicas", ge=1)

    def __post_init__(self):
        if self.seeds is not None and self.replicas is not None:
            raise ConfigError(f"replicas = {self.replicas!r} in [sweep]: give seeds or replicas, not both")

    @property
    def seed_list(self) -> list[int] | None:
        """The seeds every simulation runs (None: each its own)."""
        if self.seeds is not None:
            return list(self.seeds)
        return None if self.replicas is None else list(range(1, self.replicas + 1))

    @property
    def seeds_key(self) -> str:
        return "seeds" if self.seeds is not None else "replicas"


@dataclass(frozen=True)
class Branches:
    """``[branches]``: child runs from frames of every main run (or of the named simulations')."""

    at_strain: tuple[float, ...] = _spec((), "axial strains of the parent frames (multiples of their frame_every)")
    conditions: tuple[str, ...] = _spec((), "rotation conditions of the children", choices=ROTATION_CONDITIONS)
    increment: float = _spec(0.01, "axial strain each child runs", gt=0, lt=1)
    frame_every: float | None = _spec(None, "a child's frames every Δε (default: its parent's)", gt=0, lt=1)
    of: tuple[str, ...] | None = _spec(None, "only from the main runs of these named simulations (default: all)")

    def __post_init__(self):
        if not self.conditions:
            raise ConfigError("conditions = [] in [branches]: must list at least one of 'free', 'blocked', 'bonded'")
        if not self.at_strain:
            raise ConfigError("at_strain = [] in [branches]: must list at least one axial strain")


@dataclass(frozen=True)
class Analysis:
    """``[analysis]``: which analyses every run gets (default: every registered one)."""

    plugins: tuple[str, ...] = _spec((), "plugin names ([] or absent: every registered one)")
    modules: tuple[str, ...] = _spec((), "extra plugin modules to load, by import name")
    strain_window: float | None = _spec(
        None, "the window of axial strain of the incremental analyses (default: one frame)", gt=0, lt=1
    )


@dataclass(frozen=True)
class Report:
    """``[report]``: where the report goes and what it shows."""

    out: str | None = _spec(None, "the report's directory (default: beside the store)")
    items: tuple[str, ...] | None = _spec(None, "item labels or plugin names with a section (default: every plugin)")

    def __post_init__(self):
        if self.out is not None and Path(self.out).exists() and not Path(self.out).is_dir():
            raise ConfigError(f"out = {self.out!r} in [report]: is a file, not a directory")


@dataclass(frozen=True)
class Cluster:
    """``[cluster]``: where a sweep runs. ``kind``: "local" (a LocalCluster on this machine, or
    ``address``: an existing scheduler), "slurm" / "pbs" (dask-jobqueue: ``jobs`` batch jobs, or
    adaptive between ``min_jobs`` and ``max_jobs``, each of ``cores`` cores running
    ``processes`` single-threaded workers, with ``memory``, ``walltime``, ``queue``,
    ``account``, ``prologue`` lines before the worker starts), "subprocess" (the same jobqueue
    machinery with jobs started as local processes: what tests and laptops use).
    ``threads_per_worker`` not given: the simulations' ``[backend] threads``."""

    address: str | None = _spec(None, "an existing dask scheduler (kind = 'local')")
    workers: int | None = _spec(None, "local workers (default: one per core)", ge=1)
    threads_per_worker: int | None = _spec(None, "Taichi threads per run (default: the [backend]'s)", ge=1)
    kind: str = _spec("local", "where the workers run", choices=CLUSTER_KINDS)
    cores: int | None = _spec(None, "cores of one batch job", ge=1)
    processes: int | None = _spec(None, "worker processes of one batch job (default: its cores)", ge=1)
    memory: str | None = _spec(None, "memory of one batch job, e.g. '16 GiB'")
    walltime: str | None = _spec(None, "a batch job's time limit, e.g. '02:00:00'")
    queue: str | None = _spec(None, "the batch system's queue (partition)")
    account: str | None = _spec(None, "the account charged")
    jobs: int | None = _spec(None, "a fixed number of batch jobs", ge=1)
    min_jobs: int | None = _spec(None, "adaptive: fewest batch jobs", ge=0)
    max_jobs: int | None = _spec(None, "adaptive: most batch jobs", ge=1)
    prologue: tuple[str, ...] = _spec((), "shell lines run before a batch job's worker starts")
    interface: str | None = _spec(None, "the network interface the workers listen on")
    local_directory: str | None = _spec(None, "the workers' scratch directory")

    def __post_init__(self):
        _check_batch(self)

    @property
    def batch(self) -> bool:
        return self.kind != "local"


def _check_batch(cl: Cluster) -> None:
    """What the [cluster] keys must satisfy together (one-line errors naming the key)."""
    given = {f.name: v for f in dataclasses.fields(cl) if (v := getattr(cl, f.name)) is not None and v != ()}
    kind = cl.kind
    batch_keys = [k for k in _BATCH_KEYS if k in given]
    if kind == "local":
        if batch_keys:
            k = batch_keys[0]
            v = list(given[k]) if k == "prologue" else given[k]
            raise ConfigError(f"{k} = {v!r} in [cluster]: only for kind = slurm, pbs or subprocess (kind is 'local')")
        return
    if cl.address is not None:
        raise ConfigError(f"address = {cl.address!r} in [cluster]: kind = {kind!r} starts its own scheduler")
    for key in ("cores", "memory"):
        if key not in given:
            raise ConfigError(f"{key} in [cluster]: required for kind = {kind!r} (cores and memory of one job)")
    assert cl.cores is not None and cl.memory is not None
    if cl.processes is not None and cl.processes > cl.cores:
        raise ConfigError(f"processes = {cl.processes!r} in [cluster]: must be <= cores = {cl.cores!r}")
    if cl.jobs is not None and (cl.min_jobs is not None or cl.max_jobs is not None):
        raise ConfigError(
            f"jobs = {cl.jobs!r} in [cluster]: a fixed number of jobs, or min_jobs/max_jobs (adaptive), not both"
        )
    if (cl.min_jobs is None) != (cl.max_jobs is None):
        raise ConfigError("min_jobs / max_jobs in [cluster]: give both (adaptive scaling between them)")
    if cl.min_jobs is not None and cl.max_jobs is not None and cl.min_jobs > cl.max_jobs:
        raise ConfigError(f"min_jobs = {cl.min_jobs!r} in [cluster]: must be <= max_jobs = {cl.max_jobs!r}")
    from dask.utils import parse_bytes  # the parser dask-jobqueue itself applies

    try:
        ok = parse_bytes(cl.memory) > 0
    except (ValueError, TypeError):
        ok = False
    if not ok:
        raise ConfigError(
            f"memory = {cl.memory!r} in [cluster]: must be an amount of memory a job has, such as '4GB' or '16 GiB'"
        )
    if cl.walltime is not None and not re.fullmatch(r"(\d+-)?\d+(:\d{1,2}){0,2}", cl.walltime.strip()):
        raise ConfigError(
            f"walltime = {cl.walltime!r} in [cluster]: must be a time the batch system takes, "
            "such as '02:00:00' (HH:MM:SS), '90' (minutes) or '1-12:00:00' (D-HH:MM:SS)"
        )
    if kind == "subprocess":
        for key in ("walltime", "queue", "account"):
            if key in given:
                raise ConfigError(f"{key} = {given[key]!r} in [cluster]: only for kind = slurm or pbs")


@dataclass(frozen=True)
class Workflow:
    name: str
    store: str
    runs: tuple[RunSpec, ...]
    cluster: Cluster = field(default_factory=Cluster)
    analysis: Analysis = field(default_factory=Analysis)
    report_out: str | None = None
    report_items: tuple | None = None  # [report] items: labels or plugin names with a section (None: every plugin)
    text: str = ""

    def with_cluster_kind(self, kind: str) -> Workflow:
        """This workflow on another kind of cluster (``gkin sweep --cluster``): checked as its
        [cluster] table with that kind would be; to "local", its batch keys are dropped."""
        if kind not in CLUSTER_KINDS:
            raise ConfigError(f"cluster = {kind!r}: must be one of {', '.join(CLUSTER_KINDS)}")
        cl = self.cluster
        if kind == "local":
            cl = Cluster(address=cl.address, workers=cl.workers, threads_per_worker=cl.threads_per_worker)
        else:
            cl = dataclasses.replace(cl, kind=kind)
        return dataclasses.replace(self, cluster=cl)

    def main_runs(self) -> list[RunSpec]:
        return [r for r in self.runs if r.parent is None]

    def branch_runs(self) -> list[RunSpec]:
        return [r for r in self.runs if r.parent is not None]


def _set_dotted(d: dict, dotted: str, value, section: str) -> None:
    parts = dotted.split(".")
    sections = {f.name for f in dataclasses.fields(RunConfig)}
    if parts[0] not in sections or len(parts) > 2:
        raise ConfigError(
            f"{dotted} = {value!r} in [{section}]: unknown key (use 'section.key', "
            f"section one of {', '.join(sorted(sections - {'branch'}))}, or 'seed')"
        )
    if len(parts) == 1:
        d[parts[0]] = value
    else:
        sub = d.setdefault(parts[0], {})
        if not isinstance(sub, dict):
            raise ConfigError(f"{dotted} = {value!r} in [{section}]: {parts[0]} is not a table")
        sub[parts[1]] = value


def _axes(section: str, data) -> dict[str, list]:
    if not isinstance(data, dict):
        raise ConfigError(f"[{section}] = {data!r}: must be a table of key = [values]")
    out = {}
    for k, v in data.items():
        if not isinstance(v, list):
            raise ConfigError(f"{k} = {v!r} in [{section}]: must be a list of values")
        if not v:
            raise ConfigError(f"{k} = [] in [{section}]: must list at least one value")
        out[k] = v
    return out


def _deep_merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def _copy(d: dict) -> dict:
    return {k: _copy(v) if isinstance(v, dict) else v for k, v in d.items()}


def branch_of(
    parent: RunConfig, parent_id: str, frame: int, condition: str, increment: float, frame_every: float | None = None
) -> RunConfig:
    """The configuration of a child run (the same as ``gkin run --branch`` builds)."""
    effective = parent.branch.condition if parent.branch is not None else parent.compression.condition
    comp = dataclasses.replace(parent.compression, condition=effective)
    br = config_mod.Branch(
        parent=parent_id, frame=frame, condition=condition, increment=increment, frame_every=frame_every
    )
    cfg = dataclasses.replace(parent, compression=comp, branch=br)
    return config_mod.from_dict(config_mod.to_dict(cfg))


def _check_finite(d: dict, where: str, prefix: str = "") -> None:
    """Every number of a table (nested tables, as dotted keys, and lists included) finite: TOML
    allows inf and nan, no key of gkin does. ``where``: the table as the message names it."""
    for k, v in d.items():
        if isinstance(v, dict):
            _check_finite(v, where, f"{prefix}{k}.")
            continue
        for x in v if isinstance(v, list) else [v]:
            if isinstance(x, float) and not math.isfinite(x):
                raise ConfigError(
                    f"{prefix}{k} = {v!r} in {where}: must be finite numbers (inf and nan are not allowed)"
                )


def from_dict(data: dict, *, where: Path | None = None, text: str = "", threads: int | None = None) -> Workflow:
    """The workflow of a TOML document: its sections built and checked as their dataclasses
    declare (:class:`Sweep`, :class:`Cluster`, :class:`Branches`, :class:`Analysis`,
    :class:`Report`, each key's type and bounds by :func:`gkin.core.config.build`), then
    expanded: the simulations' configurations, the grid × zip × seeds of main runs, their
    branches. What is checked here is only what needs the expansion (a parent frame at each
    ``at_strain``, names in ``of``, a strain window the runs' frames make)."""
    for k, v in data.items():
        if isinstance(v, dict):
            _check_finite(v, f"[{k}]")
    for k in data:
        if k not in _TOP:
            raise ConfigError(f"{k} = {data[k]!r} at top level: unknown section (allowed: {', '.join(sorted(_TOP))})")
    sweep = config_mod.build(Sweep, data.get("sweep", {}), "sweep")
    name = sweep.name or (where.stem if where else "sweep")
    sims = data.get("simulation", {})
    if isinstance(sims, dict):
        sims = [sims]
    if not isinstance(sims, list) or not sims or not all(isinstance(x, dict) for x in sims):
        raise ConfigError(f"[simulation] = {sims!r}: must be a table or an array of tables [[simulation]]")
    cluster = config_mod.build(Cluster, data.get("cluster", {}), "cluster")
    bases, sim_seeds, tpw = _simulations(sims, where, cluster, threads, sweep)
    combos, grid = _combinations(data, sweep, sim_seeds)
    seen: set[str] = set()
    main = _main_runs(bases, combos, grid, sweep.seed_list, sim_seeds, seen)
    runs = [spec for spec, _ in main]
    if data.get("branches"):
        branches = config_mod.build(Branches, data["branches"], "branches")
        runs += _branch_runs(branches, main, {n for n, _ in bases}, seen)
    analysis = config_mod.build(Analysis, data.get("analysis", {}), "analysis")
    from gkin.analysis.evaluate import check_strain_window

    check_strain_window(analysis.strain_window, {r.run_id: r.cfg.physics_dict() for r in runs}, " in [analysis]")
    report = config_mod.build(Report, data.get("report", {}), "report")
    return Workflow(
        name=name,
        store=sweep.store or f"out/{name}.zarr",
        runs=tuple(runs),
        cluster=dataclasses.replace(cluster, threads_per_worker=tpw),
        analysis=analysis,
        report_out=report.out,
        report_items=report.items,
        text=text,
    )


def _simulations(sims: list[dict], where: Path | None, cluster: Cluster, threads: int | None, sweep: Sweep):
    """The base configuration of each simulation by name, each one's own seeds (its
    ``replicas``; None: [sweep]'s or its configured seed) and the threads of a run."""
    bases: list[tuple[str | None, RunConfig]] = []
    sim_seeds: dict[str | None, list[int] | None] = {}
    tpw = None
    for sim in sims:
        name_k, cfg_k, tpw_k, replicas_k = _simulation(sim, where, cluster, threads, several=len(sims) > 1)
        if name_k in sim_seeds:
            raise ConfigError(f"name = {name_k!r} in [[simulation]]: names must be unique")
        if replicas_k is not None and sweep.seed_list is not None:
            raise ConfigError(
                f"replicas = {replicas_k!r} in [[simulation]] {name_k!r}: the seeds are given by [sweep] "
                f"{sweep.seeds_key} already (one of the two, not both)"
            )
        bases.append((name_k, cfg_k))
        # replica k of a simulation: its configured seed + k (recorded as the run's seed)
        sim_seeds[name_k] = None if replicas_k is None else [cfg_k.seed + k for k in range(replicas_k)]
        tpw = tpw_k if tpw is None else tpw
    assert tpw is not None  # every workflow has a simulation
    return bases, sim_seeds, tpw


def _combinations(data: dict, sweep: Sweep, sim_seeds: dict) -> tuple[list[dict], dict]:
    """Every point of [grid] (all combinations) × [zip] (values taken together), as
    {"section.key": value}; and the grid's axes."""
    grid = _axes("grid", data.get("grid", {}))
    zipped = _axes("zip", data.get("zip", {}))
    for section, axes in (("grid", grid), ("zip", zipped)):
        for k in axes:
            if k.split(".")[0] in ("branch", "backend"):
                raise ConfigError(
                    f"{k} = {axes[k]!r} in [{section}]: [{k.split('.')[0]}] cannot be swept "
                    f"({'use [branches]' if k.startswith('branch') else 'give it in the simulation or on the command line'})"
                )
            if k == "seed" and (sweep.seed_list is not None or any(v is not None for v in sim_seeds.values())):
                raise ConfigError(
                    f"seed = {axes[k]!r} in [{section}]: the seeds are given by [sweep] "
                    f"{sweep.seeds_key} already (one of the two, not both)"
                )
    lengths = {len(v) for v in zipped.values()}
    if len(lengths) > 1:
        k = next(iter(zipped))
        raise ConfigError(
            f"{k} = {zipped[k]!r} in [zip]: every list in [zip] must have the same length (lengths {sorted(lengths)})"
        )
    combos = []
    gkeys = list(grid)
    for values in itertools.product(*(grid[k] for k in gkeys)) if gkeys else [()]:
        point = dict(zip(gkeys, values))
        if zipped:
            for i in range(next(iter(lengths))):
                combos.append({**point, **{k: v[i] for k, v in zipped.items()}})
        else:
            combos.append(point)
    return combos, grid


def _main_runs(bases, combos, grid, seeds, sim_seeds, seen: set[str]) -> list[tuple[RunSpec, str | None]]:
    """(run, its simulation's name) for every simulation × combination × seed, each run once."""
    main: list[tuple[RunSpec, str | None]] = []
    for (sim_name, base_cfg), combo in itertools.product(bases, combos):
        own = sim_seeds.get(sim_name)
        for seed in seeds or own or [base_cfg.seed]:
            d = config_mod.to_dict(base_cfg)
            d.pop("branch", None)
            varying = dict(combo) if len(bases) == 1 else {"simulation": sim_name, **combo}
            for k, v in combo.items():
                _set_dotted(d, k, v, "grid" if k in grid else "zip")
            if seeds is not None or own is not None:
                d["seed"] = seed
                varying["seed"] = seed
            try:
                cfg = config_mod.from_dict(d)
            except ConfigError as e:
                raise ConfigError(
                    f"{e} (from {', '.join(f'{k} = {v!r}' for k, v in combo.items()) or '[simulation]'})"
                ) from None
            rid = cfg.run_id()
            if rid in seen:
                other = next((n for m, n in main if m.run_id == rid and n != sim_name), None)
                if len(bases) > 1 and other is not None:
                    raise ConfigError(
                        f"name = {sim_name!r} in [[simulation]]: the same run as simulation "
                        f"{other!r} (identical physics); give them different parameters or keep one"
                    )
                continue
            seen.add(rid)
            main.append((RunSpec(rid, cfg, varying), sim_name))
    return main


def _branch_runs(br: Branches, main, names: set, seen: set[str]) -> list[RunSpec]:
    """The children of [branches]: from each main run's frame at each ``at_strain``, under each
    condition, each run once."""
    if br.of is not None:
        for o in br.of:
            if o not in names:
                raise ConfigError(
                    f"of = {list(br.of)!r} in [branches]: {o!r} is not a simulation name "
                    f"(names: {', '.join(sorted(n for n in names if n))})"
                )
    runs: list[RunSpec] = []
    inc = br.increment
    for spec, sim_name in main:
        if br.of is not None and sim_name not in br.of:
            continue
        c = spec.cfg.compression
        n_frames = int(round(c.axial_strain / c.frame_every))
        for s in br.at_strain:
            k = int(round(s / c.frame_every))
            if abs(k * c.frame_every - s) > 1e-9 or not 0 <= k <= n_frames:
                raise ConfigError(
                    f"at_strain = {s!r} in [branches]: must be a multiple of frame_every = "
                    f"{c.frame_every!r} within [0, {c.axial_strain!r}]"
                )
            if s + inc >= 1.0:
                raise ConfigError(
                    f"increment = {inc!r} in [branches]: from at_strain = {s!r} a branch would end "
                    f"at {s + inc:g}; it must end below an axial strain of 1"
                )
            for cond in br.conditions:
                try:
                    cfg = branch_of(spec.cfg, spec.run_id, k, cond, inc, br.frame_every)
                except ConfigError as e:
                    raise ConfigError(f"{e} (from [branches])") from None
                rid = cfg.run_id()
                if rid in seen:
                    continue
                seen.add(rid)
                runs.append(RunSpec(rid, cfg, {**spec.varying, "branch": f"{cond}@{s:g}"}, parent=spec.run_id))
    return runs


def _simulation(sim: dict, where: Path | None, cl: Cluster, threads: int | None, several: bool):
    """One [simulation] table (or one of [[simulation]]): (name, base configuration, threads)."""
    sim = _copy(sim)
    name = sim.pop("name", None)
    replicas = sim.pop("replicas", None)
    where_s = f"[[simulation]] {name!r}" if several else "[simulation]"
    if several and not isinstance(name, str):
        raise ConfigError(f"name = {name!r} in [[simulation]]: each simulation needs a name (a string)")
    if replicas is not None and (isinstance(replicas, bool) or not isinstance(replicas, int) or replicas < 1):
        raise ConfigError(f"replicas = {replicas!r} in {where_s}: must be a whole number of replicas >= 1")
    base = sim.pop("base", None)
    if base is not None:
        if not isinstance(base, str):
            raise ConfigError(f"base = {base!r} in {where_s}: must be a path (string)")
        bp = (where.parent / base) if where is not None else Path(base)
        if not bp.is_file():
            raise ConfigError(f"base = {base!r} in {where_s}: no such file ({bp})")
        try:
            sim = _deep_merge(tomllib.loads(bp.read_text(encoding="utf-8")), sim)
        except UnicodeDecodeError as e:
            raise ConfigError(f"base = {base!r} in {where_s}: {bp} is not UTF-8 text (byte {e.start})") from None
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"base = {base!r} in {where_s}: not valid TOML ({e})") from None
        _check_finite(sim, where_s)
    if "branch" in sim:
        raise ConfigError(
            f"branch = {sim['branch']!r} in {where_s}{' (or its base)' if base else ''}: a simulation "
            "is a main run (a workflow's branches come from [branches], one branch from gkin run "
            "--branch)"
        )
    backend = sim.get("backend", {})
    if threads is not None:
        tpw, key = threads, "--threads"
    elif cl.threads_per_worker is not None:
        tpw, key = cl.threads_per_worker, "threads_per_worker = {!r} in [cluster]"
    else:
        tpw = backend.get("threads", 1) if isinstance(backend, dict) else 1
        key = (
            f"threads = {{!r}} in [{where_s[1:-1]}.backend]"
            if not several
            else f"threads = {{!r}} in the [backend] of {where_s}"
        )
    if isinstance(tpw, bool) or not isinstance(tpw, int) or tpw < 1:
        what = f"--threads {tpw!r}" if key == "--threads" else key.format(tpw)
        raise ConfigError(f"{what}: must be a whole number of threads >= 1")
    sim.setdefault("backend", {})["threads"] = tpw
    try:
        cfg = config_mod.from_dict(sim)
    except ConfigError as e:
        raise ConfigError(f"{e} (in {where_s})") from None
    return name, cfg, tpw, replicas


def load(path: str | Path, *, threads: int | None = None) -> Workflow:
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"workflow = {str(p)!r}: no such file")
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(f"workflow = {str(p)!r}: not UTF-8 text (byte {e.start})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"workflow = {str(p)!r}: not valid TOML ({e})") from None
    return from_dict(data, where=p, text=text, threads=threads)
