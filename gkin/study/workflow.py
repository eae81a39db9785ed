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
from gkin.core.config import ConfigError, RunConfig

_SWEEP_KEYS = {"name": str, "store": str, "seeds": list, "replicas": int}
_BRANCH_KEYS = {"at_strain": list, "conditions": list, "increment": float, "frame_every": float, "of": list}
_ANALYSIS_KEYS = {"plugins": list, "modules": list, "strain_window": float}
_CLUSTER_KEYS = {
    "address": str,
    "workers": int,
    "threads_per_worker": int,
    "kind": str,
    "cores": int,
    "processes": int,
    "memory": str,
    "walltime": str,
    "queue": str,
    "account": str,
    "jobs": int,
    "min_jobs": int,
    "max_jobs": int,
    "prologue": list,
    "interface": str,
    "local_directory": str,
}
CLUSTER_KINDS = ("local", "slurm", "pbs", "subprocess")
_REPORT_KEYS = {"out": str, "items": list}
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
class Cluster:
    """Where a sweep runs. ``kind``: "local" (a LocalCluster on this machine, or ``address``: an
    existing scheduler), "slurm" / "pbs" (dask-jobqueue: ``jobs`` batch jobs, or adaptive
    between ``min_jobs`` and ``max_jobs``, each of ``cores`` cores running ``processes``
    single-threaded workers, with ``memory``, ``walltime``, ``queue``, ``account``, ``prologue``
    lines before the worker starts), "subprocess" (the same jobqueue machinery with jobs started
    as local processes: what tests and laptops use)."""

    address: str | None = None
    workers: int | None = None
    threads_per_worker: int = 1
    kind: str = "local"
    cores: int | None = None
    processes: int | None = None
    memory: str | None = None
    walltime: str | None = None
    queue: str | None = None
    account: str | None = None
    jobs: int | None = None
    min_jobs: int | None = None
    max_jobs: int | None = None
    prologue: tuple[str, ...] = ()
    interface: str | None = None
    local_directory: str | None = None

    @property
    def batch(self) -> bool:
        return self.kind != "local"


@dataclass(frozen=True)
class Analysis:
    plugins: tuple[str, ...] = ()
    modules: tuple[str, ...] = ()
    strain_window: float | None = None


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

    def main_runs(self) -> list[RunSpec]:
        return [r for r in self.runs if r.parent is None]

    def branch_runs(self) -> list[RunSpec]:
        return [r for r in self.runs if r.parent is not None]


def check_cluster(cl: dict) -> None:
    """The [cluster] table's batch keys (one-line errors naming key, value and what is allowed)."""
    kind = cl.get("kind", "local")
    if kind not in CLUSTER_KINDS:
        raise ConfigError(f"kind = {kind!r} in [cluster]: must be one of {', '.join(CLUSTER_KINDS)}")
    batch_keys = [
        k
        for k in (
            "cores",
            "processes",
            "memory",
            "walltime",
            "queue",
            "account",
            "jobs",
            "min_jobs",
            "max_jobs",
            "prologue",
            "interface",
            "local_directory",
        )
        if k in cl
    ]
    if kind == "local":
        if batch_keys:
            raise ConfigError(
                f"{batch_keys[0]} = {cl[batch_keys[0]]!r} in [cluster]: only for kind = slurm, pbs "
                "or subprocess (kind is 'local')"
            )
        return
    if "address" in cl:
        raise ConfigError(f"address = {cl['address']!r} in [cluster]: kind = {kind!r} starts its own scheduler")
    for key in ("cores", "memory"):
        if key not in cl:
            raise ConfigError(f"{key} in [cluster]: required for kind = {kind!r} (cores and memory of one job)")
    for key in ("cores", "processes", "jobs", "min_jobs", "max_jobs"):
        if key in cl and cl[key] < (0 if key == "min_jobs" else 1):
            raise ConfigError(f"{key} = {cl[key]!r} in [cluster]: must be >= {0 if key == 'min_jobs' else 1}")
    if cl.get("processes", 1) > cl["cores"]:
        raise ConfigError(f"processes = {cl['processes']!r} in [cluster]: must be <= cores = {cl['cores']!r}")
    if "jobs" in cl and ("min_jobs" in cl or "max_jobs" in cl):
        raise ConfigError(
            f"jobs = {cl['jobs']!r} in [cluster]: a fixed number of jobs, or min_jobs/max_jobs (adaptive), not both"
        )
    if ("min_jobs" in cl) != ("max_jobs" in cl):
        raise ConfigError("min_jobs / max_jobs in [cluster]: give both (adaptive scaling between them)")
    if "min_jobs" in cl and cl["min_jobs"] > cl["max_jobs"]:
        raise ConfigError(f"min_jobs = {cl['min_jobs']!r} in [cluster]: must be <= max_jobs = {cl['max_jobs']!r}")
    if "memory" in cl:
        from dask.utils import parse_bytes  # the parser dask-jobqueue itself applies

        try:
            ok = parse_bytes(cl["memory"]) > 0
        except (ValueError, TypeError):
            ok = False
        if not ok:
            raise ConfigError(
                f"memory = {cl['memory']!r} in [cluster]: must be an amount of memory a job has, "
                "such as '4GB' or '16 GiB'"
            )
    if "walltime" in cl and not re.fullmatch(r"(\d+-)?\d+(:\d{1,2}){0,2}", cl["walltime"].strip()):
        raise ConfigError(
            f"walltime = {cl['walltime']!r} in [cluster]: must be a time the batch system takes, "
            "such as '02:00:00' (HH:MM:SS), '90' (minutes) or '1-12:00:00' (D-HH:MM:SS)"
        )
    if not all(isinstance(x, str) for x in cl.get("prologue", [])):
        raise ConfigError(f"prologue = {cl['prologue']!r} in [cluster]: must be a list of shell lines")
    if kind == "subprocess":
        for key in ("walltime", "queue", "account"):
            if key in cl:
                raise ConfigError(f"{key} = {cl[key]!r} in [cluster]: only for kind = slurm or pbs")


def _check_table(section: str, data, allowed: dict) -> dict:
    if not isinstance(data, dict):
        raise ConfigError(f"[{section}] = {data!r}: must be a table")
    for k, v in data.items():
        if k not in allowed:
            raise ConfigError(f"{k} = {v!r} in [{section}]: unknown key (allowed: {', '.join(sorted(allowed))})")
        tp = allowed[k]
        ok = (
            isinstance(v, tp)
            and not isinstance(v, bool)
            or (tp is float and isinstance(v, int) and not isinstance(v, bool))
        )
        if not ok:
            word = {str: "a string", int: "an integer", float: "a number", list: "a list"}[tp]
            raise ConfigError(f"{k} = {v!r} in [{section}]: must be {word}")
    return data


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
    for k, v in data.items():
        if isinstance(v, dict):
            _check_finite(v, f"[{k}]")
    for k in data:
        if k not in _TOP:
            raise ConfigError(f"{k} = {data[k]!r} at top level: unknown section (allowed: {', '.join(sorted(_TOP))})")
    sweep = _check_table("sweep", data.get("sweep", {}), _SWEEP_KEYS)
    name = sweep.get("name", where.stem if where else "sweep")
    store = sweep.get("store", f"out/{name}.zarr")
    if "seeds" in sweep and "replicas" in sweep:
        raise ConfigError(f"replicas = {sweep['replicas']!r} in [sweep]: give seeds or replicas, not both")
    seeds = None
    if "seeds" in sweep:
        seeds = sweep["seeds"]
        if not seeds or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds):
            raise ConfigError(f"seeds = {seeds!r} in [sweep]: must be a non-empty list of integers >= 0")
    elif "replicas" in sweep:
        if sweep["replicas"] < 1:
            raise ConfigError(f"replicas = {sweep['replicas']!r} in [sweep]: must be >= 1")
        seeds = list(range(1, sweep["replicas"] + 1))

    sims = data.get("simulation", {})
    if isinstance(sims, dict):
        sims = [sims]
    if not isinstance(sims, list) or not sims or not all(isinstance(x, dict) for x in sims):
        raise ConfigError(f"[simulation] = {sims!r}: must be a table or an array of tables [[simulation]]")
    cl = _check_table("cluster", data.get("cluster", {}), _CLUSTER_KEYS)
    if cl.get("workers") is not None and cl["workers"] < 1:
        raise ConfigError(f"workers = {cl['workers']!r} in [cluster]: must be >= 1")
    check_cluster(cl)
    bases: list[tuple[str | None, RunConfig]] = []
    sim_seeds: dict[str | None, list[int] | None] = {}
    tpw = None
    names: set[str] = set()
    for sim in sims:
        name_k, cfg_k, tpw_k, replicas_k = _simulation(sim, where, cl, threads, several=len(sims) > 1)
        if name_k in names:
            raise ConfigError(f"name = {name_k!r} in [[simulation]]: names must be unique")
        if replicas_k is not None and seeds is not None:
            raise ConfigError(
                f"replicas = {replicas_k!r} in [[simulation]] {name_k!r}: the seeds are given by [sweep] "
                f"{'seeds' if 'seeds' in sweep else 'replicas'} already (one of the two, not both)"
            )
        names.add(name_k)
        bases.append((name_k, cfg_k))
        # replica k of a simulation: its configured seed + k (recorded as the run's seed)
        sim_seeds[name_k] = None if replicas_k is None else [cfg_k.seed + k for k in range(replicas_k)]
        tpw = tpw_k if tpw is None else tpw
    grid = _axes("grid", data.get("grid", {}))
    zipped = _axes("zip", data.get("zip", {}))
    for section, axes in (("grid", grid), ("zip", zipped)):
        for k in axes:
            if k.split(".")[0] in ("branch", "backend"):
                raise ConfigError(
                    f"{k} = {axes[k]!r} in [{section}]: [{k.split('.')[0]}] cannot be swept "
                    f"({'use [branches]' if k.startswith('branch') else 'give it in the simulation or on the command line'})"
                )
            if k == "seed" and (seeds is not None or any(v is not None for v in sim_seeds.values())):
                raise ConfigError(
                    f"seed = {axes[k]!r} in [{section}]: the seeds are given by [sweep] "
                    f"{'seeds' if 'seeds' in sweep else 'replicas'} already (one of the two, not both)"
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

    runs: list[RunSpec] = []
    seen: set[str] = set()
    main: list[tuple[RunSpec, dict, str | None]] = []
    for (sim_name, base_cfg), combo in itertools.product(bases, combos):
        own = sim_seeds.get(sim_name)
        for seed in seeds or own or [base_cfg.seed]:
            d = config_mod.to_dict(base_cfg)
            d.pop("branch", None)
            varying = dict(combo) if len(bases) == 1 else {"simulation": sim_name, **combo}
            for k, v in combo.items():
                section = "grid" if k in grid else "zip"
                _set_dotted(d, k, v, section)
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
                if len(bases) > 1 and any(m[0].run_id == rid and m[2] != sim_name for m in main):
                    other = next(m[2] for m in main if m[0].run_id == rid)
                    raise ConfigError(
                        f"name = {sim_name!r} in [[simulation]]: the same run as simulation "
                        f"{other!r} (identical physics); give them different parameters or keep one"
                    )
                continue
            seen.add(rid)
            spec = RunSpec(rid, cfg, varying)
            runs.append(spec)
            main.append((spec, varying, sim_name))

    br = _check_table("branches", data.get("branches", {}), _BRANCH_KEYS)
    if br:
        conds = br.get("conditions", [])
        strains = br.get("at_strain", [])
        if not conds:
            raise ConfigError("conditions = [] in [branches]: must list at least one of 'free', 'blocked', 'bonded'")
        for c in conds:
            if c not in config_mod.ROTATION_CONDITIONS:
                raise ConfigError(
                    f"conditions = {conds!r} in [branches]: {c!r} is not one of 'free', 'blocked', 'bonded'"
                )
        if not strains:
            raise ConfigError("at_strain = [] in [branches]: must list at least one axial strain")
        inc = float(br.get("increment", 0.01))
        if not 0 < inc < 1:
            raise ConfigError(f"increment = {inc!r} in [branches]: must be in (0, 1)")
        fe = br.get("frame_every")
        of = br.get("of")
        if of is not None:
            for o in of:
                if o not in names:
                    raise ConfigError(
                        f"of = {of!r} in [branches]: {o!r} is not a simulation name "
                        f"(names: {', '.join(sorted(n for n in names if n))})"
                    )
        for spec, varying, sim_name in main:
            if of is not None and sim_name not in of:
                continue
            c = spec.cfg.compression
            n_frames = int(round(c.axial_strain / c.frame_every))
            for s in strains:
                if not isinstance(s, (int, float)) or isinstance(s, bool):
                    raise ConfigError(f"at_strain = {strains!r} in [branches]: must be numbers")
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
                for cond in conds:
                    try:
                        cfg = branch_of(spec.cfg, spec.run_id, k, cond, inc, fe)
                    except ConfigError as e:
                        raise ConfigError(f"{e} (from [branches])") from None
                    rid = cfg.run_id()
                    if rid in seen:
                        continue
                    seen.add(rid)
                    runs.append(RunSpec(rid, cfg, {**varying, "branch": f"{cond}@{s:g}"}, parent=spec.run_id))

    an = _check_table("analysis", data.get("analysis", {}), _ANALYSIS_KEYS)
    for key in ("plugins", "modules"):
        if not all(isinstance(p, str) for p in an.get(key, [])):
            raise ConfigError(f"{key} = {an[key]!r} in [analysis]: must be a list of names")
    sw = an.get("strain_window")
    if sw is not None and not (math.isfinite(sw) and 0 < sw < 1):
        raise ConfigError(f"strain_window = {sw!r} in [analysis]: must be a number in (0, 1)")
    from gkin.analysis.evaluate import check_strain_window

    check_strain_window(sw, {r.run_id: r.cfg.physics_dict() for r in runs}, " in [analysis]")
    rep = _check_table("report", data.get("report", {}), _REPORT_KEYS)
    if "items" in rep and not all(isinstance(x, str) for x in rep["items"]):
        raise ConfigError(f"items = {rep['items']!r} in [report]: must be a list of item labels or plugin names")
    if rep.get("out") is not None and Path(rep["out"]).exists() and not Path(rep["out"]).is_dir():
        raise ConfigError(f"out = {rep['out']!r} in [report]: is a file, not a directory")
    assert tpw is not None  # every workflow has a simulation
    batch: dict[str, Any] = {
        k: (tuple(v) if k == "prologue" else v)
        for k, v in cl.items()
        if k not in ("address", "workers", "threads_per_worker")
    }
    return Workflow(
        name=name,
        store=store,
        runs=tuple(runs),
        cluster=Cluster(address=cl.get("address"), workers=cl.get("workers"), threads_per_worker=tpw, **batch),
        analysis=Analysis(
            plugins=tuple(an.get("plugins", ())),
            modules=tuple(an.get("modules", ())),
            strain_window=an.get("strain_window"),
        ),
        report_out=rep.get("out"),
        report_items=tuple(rep["items"]) if "items" in rep else None,
        text=text,
    )


def _simulation(sim: dict, where: Path | None, cl: dict, threads: int | None, several: bool):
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
    elif "threads_per_worker" in cl:
        tpw, key = cl["threads_per_worker"], "threads_per_worker = {!r} in [cluster]"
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
