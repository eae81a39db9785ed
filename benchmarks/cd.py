"""Contact-dynamics throughput on the Tab. II samples, one JSON object per line.

For each material of Tab. II (2000 rigid disks, polygons, elongated polygons; ``configs/
cd_tab2_*.toml``) the consolidated sample is taken from frame 0 of that run in ``--store`` (the
store ``gkin sweep workflows/rotation.toml`` writes), or generated and consolidated here when
the store does not hold it; then ``--reps`` timed advances of ``--steps`` steps of the biaxial
compression (kernels compiled before the clock starts). Printed per material: the best
repetition and the spread of

- ``contact_iterations_per_s``: force-carrying contact points × sweeps × steps / time, the
  peer's measure (Chipmunk's arbiters' points × iterations × steps / time);
- ``candidate_iterations_per_s``: every pair within the alert distance, the same way;

with the peer, pymunk 7.3.1 (Chipmunk2D, ``../shared/peers/pymunk_cd/run.sh``, 100 iterations a
step, same grains), run ``--reps`` times from this process tree in the same sitting (disks and
polygons: the peer has no elongated grains). Then, for each Tab. II run the store holds
complete, its wall time to 20 % axial strain and their sum.

    python benchmarks/cd.py --store out/rotation.zarr
    python benchmarks/cd.py --steps 200 --shapes disks --no-peer
    python benchmarks/cd.py --threads 2 --shapes disks polygons         # the parallel solver's scaling
    python benchmarks/cd.py --threads 2 --compare-kernels --reference-order  # its friction angles
    python benchmarks/cd.py --threads 2 --compare-kernels --store out/tab2-ensemble.zarr  # on five seeds
    python benchmarks/cd.py --threads 2 --compare-kernels --shapes polygons --seeds 6 7 8 9 10 \
        --store out/tab2-ensemble.zarr                                   # more (tab2_ensemble_polygons.toml)
    python benchmarks/cd.py --ensemble-of benchmarks/results/tab2_compare_kernels.jsonl  # every sitting's tests
    python benchmarks/cd.py --arch gpu --tiles 50 500 --shapes disks       # the colours kernel, 1e5 and 1e6

``--threads T`` measures the threads kernel (gkin.engines.cd.parallel) against the serial one on
T threads, on the Tab. II sample tiled 1, 4 and 10 times (2000 to 20000 grains; the tiles' seams
are not in equilibrium, so the first steps need more sweeps than a consolidated sample: the rate
per contact iteration is the measure, as for the peer), and prints where it starts to pay.

What limits it: the Gauss–Seidel sweeps, sequential by nature: each local solve reads and
writes its two bodies' velocities, which the next often shares; the sweeps between two full ones
visit only the contacts carrying an impulse, and do not sum |Δr|², |r|² (only full sweeps are
checked). On the polygons the sweeps take ~85 % of a step, the detection 13 % (separating axes
over every vertex slot, unrolled; benchmarks/log/2026-12-15_to_18.md).
Neither consecutive solves on disjoint bodies (a sweep of two interleaved halves) nor local
solves without branches (every case computed, the answer selected) were faster
(``benchmarks/log/2026-12-15_to_18.md``): the local solve's own arithmetic and loads, not a chain between
solves nor mispredicted branches, set the rate.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHAPES = ("disks", "polygons", "elongated")


def peer(reps: int) -> dict:
    """Best of ``reps`` runs of the pymunk peer, by shape ({} when it cannot run here)."""
    import re
    import subprocess

    script = ROOT.parent / "shared" / "peers" / "pymunk_cd" / "run.sh"
    best: dict = {}
    for _ in range(reps):
        out = subprocess.run(["bash", str(script)], capture_output=True, text=True)
        for line in out.stdout.splitlines():
            if re.match(r'\{"engine": "pymunk"', line):
                d = json.loads(line)
                best.setdefault(d["shape"], []).append(d)
    return {
        k: {
            "rate": max(x["contact_iterations_per_s"] for x in v),
            "spread": [min(x["contact_iterations_per_s"] for x in v), max(x["contact_iterations_per_s"] for x in v)],
            "reps": len(v),
            "contacts": v[0]["contacts"],
        }
        for k, v in best.items()
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", default=str(ROOT / "out" / "rotation.zarr"))
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--reps", type=int, default=3, help="timed repetitions a figure (the best is reported)")
    ap.add_argument("--shapes", nargs="*", default=list(SHAPES), choices=SHAPES)
    ap.add_argument("--no-peer", action="store_true", help="do not run the pymunk peer")
    ap.add_argument(
        "--threads",
        type=int,
        default=1,
        help="> 1: the parallel solver's scaling instead (threads kernel against the serial one)",
    )
    ap.add_argument(
        "--tiles",
        type=int,
        nargs="*",
        default=[1, 4, 10],
        help="with --threads: sample sizes, in copies of the 2000-grain sample",
    )
    ap.add_argument(
        "--arch",
        default="cpu",
        choices=("cpu", "gpu"),
        help="with --threads: gpu measures the colours kernel (the engine's on a GPU) alone",
    )
    ap.add_argument(
        "--reference-order",
        action="store_true",
        help="with --compare-kernels: also the serial kernel sweeping backward (what an order alone changes)",
    )
    ap.add_argument(
        "--reference-only",
        action="store_true",
        help="with --compare-kernels: only the serial kernel sweeping backward (not the threads kernel)",
    )
    ap.add_argument(
        "--seeds",
        type=int,
        nargs="*",
        default=None,
        help="with --compare-kernels: only these seeds of the store (the ensemble line then covers them)",
    )
    ap.add_argument(
        "--compare-kernels",
        action="store_true",
        help="with --threads: each Tab. II test of the store run again from its frame 0 with the threads "
        "kernel, its friction angles against the stored (serial) run's",
    )
    ap.add_argument(
        "--ensemble-of",
        nargs="+",
        metavar="JSONL",
        help="the ensemble lines of saved --compare-kernels output (files of its JSON lines), nothing run",
    )
    args = ap.parse_args(argv)
    if args.ensemble_of:
        return ensemble_of(args.ensemble_of)
    if args.threads > 1 or args.arch == "gpu":
        return compare_kernels(args) if args.compare_kernels else scaling(args)

    from gkin.core import config
    from gkin.engines.shared import backend
    from gkin.engines.shared.biaxial import BiaxialTest
    from gkin.store import open_store

    backend.init("cpu", 1, "f64")
    peers = {} if args.no_peer else peer(args.reps)
    store = None
    if Path(args.store).exists():
        store = open_store(args.store, mode="r")
    walls = []
    for shape in args.shapes:
        cfg = config.load(ROOT / "configs" / f"cd_tab2_{shape}.toml")
        rid = cfg.run_id()
        run = store.run(rid) if store is not None and rid in store else None
        test = BiaxialTest(cfg)
        info = {}
        if run is not None and run.n_frames > 0:
            test.restore(run.grains(), run.attrs["reference"], run.state(0))
            test.sys.set_condition(cfg.compression.condition)
            info["sample"] = f"frame 0 of {rid}"
        else:
            t0 = time.perf_counter()
            test.prepare()
            info.update(
                sample="prepared here",
                consolidate_s=round(time.perf_counter() - t0, 1),
                consolidation_steps=test.prepared["steps"],
            )
        test.sys.advance(5)  # compile, warm start
        per_contact, per_candidate, sweeps, steps_s = [], [], [], []
        for _ in range(args.reps):
            t0 = time.perf_counter()
            d = test.sys.advance(args.steps)
            el = time.perf_counter() - t0
            ips = d["mean_iterations"]
            per_contact.append(ips * d["n_contacts"] * args.steps / el)
            per_candidate.append(ips * d["candidates"] * args.steps / el)
            sweeps.append(ips)
            steps_s.append(args.steps / el)
        k = max(range(args.reps), key=lambda q: per_contact[q])
        out = {
            "engine": "cd",
            "shape": cfg.sample.shape,
            "n": cfg.sample.n_grains,
            "threads": 1,
            "arch": "cpu",
            "steps": args.steps,
            "reps": args.reps,
            "contacts": d["n_contacts"],
            "candidates": d["candidates"],
            "contact_iterations_per_s": float(f"{per_contact[k]:.3g}"),
            "spread": [float(f"{min(per_contact):.3g}"), float(f"{max(per_contact):.3g}")],
            "candidate_iterations_per_s": float(f"{per_candidate[k]:.3g}"),
            "sweeps_per_step": round(sweeps[k], 1),
            "steps_per_s": round(steps_s[k], 2),
            "unconverged_steps": d["unconverged_steps"],
            **info,
        }
        p = peers.get(shape)
        if p is not None:
            out.update(
                peer="pymunk 7.3.1 (Chipmunk2D), 100 iterations a step",
                peer_contact_iterations_per_s=p["rate"],
                peer_spread=p["spread"],
                ratio_to_peer=round(per_contact[k] / p["rate"], 2),
            )
        out["limited_by"] = (
            "sequential Gauss-Seidel sweeps: each local solve's arithmetic and loads (its two "
            "bodies' velocities, which the next solve often shares); neither solves on disjoint "
            "bodies in turn nor branch-free solves were faster"
            + ("; the polygons' detection under 15 % of a step (perf)" if shape != "disks" else "")
        )
        print(json.dumps(out), flush=True)
        test.release()
        if run is not None and run.complete:
            t = run.attrs.get("timings", {})
            walls.append(t.get("wall_s", float("nan")))
            print(
                json.dumps(
                    {
                        "tab2_run": shape,
                        "run_id": rid,
                        "wall_s": round(t.get("wall_s", float("nan")), 1),
                        "consolidate_s": round(t.get("consolidate_s", float("nan")), 1),
                        "compress_s": round(t.get("compress_s", float("nan")), 1),
                        "steps": t.get("steps"),
                        "worker": run.attrs.get("worker"),
                    }
                ),
                flush=True,
            )
    if len(walls) == len(SHAPES):
        print(
            json.dumps(
                {
                    "tab2_runs_total_wall_s": round(sum(walls), 1),
                    "note": "sum of the three runs' own wall times; a sweep on 2 workers overlaps them",
                }
            )
        )
    return 0


def _sample_cache(run_id: str) -> Path:
    """Where a Tab. II sample is kept between sittings (beside benchmarks/dem.py's packings)."""
    import os

    base = Path(os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache"))) / "gkin-bench"
    base.mkdir(parents=True, exist_ok=True)
    return base / f"cd_sample_{run_id}.pkl"


def sample(shape: str, store_path: str) -> tuple:
    """(configuration, grains, reference, state) of the Tab. II sample: frame 0 of its run in the
    store; where the store does not hold it, the copy last kept in the benchmarks' cache (keyed by
    the run's id, i.e. its configuration); else prepared here (untimed). The one used is kept in
    that cache, so that a machine without the store (or zarr: benchmarks/gpu/) has it."""
    import pickle

    from gkin.core import config
    from gkin.engines.shared.biaxial import BiaxialTest

    cfg = config.load(ROOT / "configs" / f"cd_tab2_{shape}.toml")
    cache = _sample_cache(cfg.run_id())
    out = None
    if Path(store_path).exists():
        from gkin.store import open_store

        store = open_store(store_path, mode="r")
        if cfg.run_id() in store and store.run(cfg.run_id()).n_frames > 0:
            run = store.run(cfg.run_id())
            out = cfg, run.grains(), run.attrs["reference"], run.state(0)
    if out is None and cache.exists():
        with open(cache, "rb") as f:
            return (cfg, *pickle.load(f))
    if out is None:
        bt = BiaxialTest(cfg)
        bt.prepare()
        out = cfg, bt.grain_arrays(), bt.reference.as_dict(), bt.frame().as_dict()
        bt.release()
    tmp = cache.with_suffix(".tmp")
    with open(tmp, "wb") as f:
        pickle.dump(out[1:], f)
    tmp.replace(cache)
    return out


def scaling(args) -> int:
    """The threads kernel against the serial kernel on ``args.threads`` threads, per shape and
    size (the Tab. II sample tiled on a grid: ``benchmarks/dem.py``'s ``tiled``, ids tile by
    tile, each tile numbered along its height as the preparation numbers grains). One JSON line a
    figure, then the crossover per shape."""
    import importlib.util

    from gkin.core import config
    from gkin.engines.cd import ContactDynamics
    from gkin.engines.shared import backend
    from gkin.engines.shared.biaxial import BiaxialTest

    backend.init(args.arch, args.threads, "f64")
    kernels = ("serial", "threads") if args.arch == "cpu" else ("colours",)
    spec = importlib.util.spec_from_file_location("bench_dem", ROOT / "benchmarks" / "dem.py")
    bench_dem = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench_dem)
    for shape in args.shapes:
        cfg0, grains, reference, state = sample(shape, args.store)
        ratios = {}
        for m in args.tiles:
            pk = bench_dem.tiled({"grains": grains, "reference": reference, "state": state, "prep_s": 0.0}, m)
            raw = config.to_dict(cfg0)
            raw["sample"]["n_grains"] = n = len(pk["state"]["position"])
            raw["backend"] = {"threads": args.threads}
            steps = max(5, min(args.steps, 200000 // n))
            res = {}
            ContactDynamics.FORCE_KERNEL = None
            auto = ContactDynamics.kernel_for(n, args.threads)
            for kernel in kernels:
                ContactDynamics.FORCE_KERNEL = kernel
                t = BiaxialTest(config.from_dict(raw))
                t.restore(pk["grains"], pk["reference"], pk["state"])
                t.sys.set_condition(cfg0.compression.condition)
                t.sys.advance(3)  # compile, warm start
                rates, cand, sweeps = [], [], []
                r0 = t.sys.diagnostics()["rebuilds"]
                for _ in range(args.reps):
                    t0 = time.perf_counter()
                    d = t.sys.advance(steps)
                    el = time.perf_counter() - t0
                    rates.append(d["mean_iterations"] * d["n_contacts"] * steps / el)
                    cand.append(d["mean_iterations"] * d["candidates"] * steps / el)
                    sweeps.append(d["mean_iterations"])
                k = max(range(args.reps), key=lambda q: rates[q])
                res[kernel] = rates[k]
                line = {
                    "engine": "cd",
                    "shape": cfg0.sample.shape,
                    "n": n,
                    "threads": args.threads,
                    "arch": args.arch,
                    "kernel": kernel,
                    "engine_default_kernel": auto,
                    "engine_switches_at_n": ContactDynamics.PARALLEL_MIN_GRAINS,
                    "steps": steps,
                    "reps": args.reps,
                    "contact_iterations_per_s": float(f"{rates[k]:.3g}"),
                    "spread": [float(f"{min(rates):.3g}"), float(f"{max(rates):.3g}")],
                    "candidate_iterations_per_s": float(f"{cand[k]:.3g}"),
                    "sweeps_per_step": round(sweeps[k], 1),
                    "candidates": d["candidates"],
                    "rebuilds": d["rebuilds"] - r0,
                }
                if kernel == "colours":
                    line["limited_by"] = (
                        "per sweep one launch of five parallel loops (four colours, the serial lane's "
                        "walls on one thread), the host launching each sweep; the partition's prefix over "
                        "the lanes blocked (gkin.engines.shared.scan), the grains' box and the contacts' "
                        "count atomics on a few addresses"
                    )
                elif kernel == "threads":
                    line["ratio_to_serial"] = round(rates[k] / res["serial"], 2)
                    line["limited_by"] = (
                        "per sweep: the four colours' lanes then the walls' serial lane, a spin barrier "
                        "after each (~0.2 us); the lanes' imbalance and the serial lane (walls) wait at "
                        "the barriers; thread 0 alone: the rebuild check and the walls' motion"
                    )
                else:
                    line["limited_by"] = "sequential Gauss-Seidel sweeps (one thread)"
                print(json.dumps(line), flush=True)
                t.release()
            if "threads" in res:
                ratios[n] = res["threads"] / res["serial"]
        if not ratios:
            continue
        pays = [n for n, r in sorted(ratios.items()) if r > 1.0]
        print(
            json.dumps(
                {
                    "engine": "cd",
                    "shape": shape,
                    "threads": args.threads,
                    "scaling": {str(n): round(r, 2) for n, r in sorted(ratios.items())},
                    "threads_kernel_pays_from_n": pays[0] if pays else None,
                    "engine_switches_at_n": ContactDynamics.PARALLEL_MIN_GRAINS,
                }
            ),
            flush=True,
        )
    return 0


def summary(values):
    """Mean, standard deviation and standard error of the mean (°, rounded)."""
    import math

    import numpy as np

    v = np.asarray(values, float)
    sd = float(v.std(ddof=1)) if len(v) > 1 else float("nan")
    return round(float(v.mean()), 2), round(sd, 2), round(sd / math.sqrt(len(v)), 2)


def equivalence(values, margin=0.5):
    """Student-t intervals of the mean paired difference: the two-sided 95 % one, and the 90 %
    one of the two one-sided tests (TOST, 5 % each side) that decides equivalence within
    ±margin: 'equivalent' when the 90 % interval lies inside it, 'different' when the 95 %
    interval lies outside, else 'undecided'."""
    import math

    import numpy as np
    from scipy import stats

    v = np.asarray(values, float)
    m, se, dof = float(v.mean()), float(v.std(ddof=1)) / math.sqrt(len(v)), len(v) - 1
    ci95 = (m - stats.t.ppf(0.975, dof) * se, m + stats.t.ppf(0.975, dof) * se)
    ci90 = (m - stats.t.ppf(0.95, dof) * se, m + stats.t.ppf(0.95, dof) * se)
    verdict = (
        "equivalent"
        if -margin < ci90[0] and ci90[1] < margin
        else "different"
        if ci95[0] > margin or ci95[1] < -margin
        else "undecided"
    )
    return [round(float(x), 2) for x in ci95], [round(float(x), 2) for x in ci90], verdict


def ensemble(shape: str, rows: list[dict], names: list[str]) -> dict:
    """The ensemble line of one material: over its tests (``rows``, one a seed, as
    :func:`compare_kernels` prints them), the serial peaks' mean and scatter, and for each other
    solver in ``names`` the paired differences of its peak and late mean from the serial run's:
    mean, sd, standard error, t intervals and the verdict on the 0.5° criterion (the issue's is on
    the peak; the late mean's is the same test of the plateau)."""
    ens = {"ensemble": shape, "seeds": [r["seed"] for r in rows], "n_tests": len(rows)}
    for key in ("serial_peak_deg", "serial_late_mean_deg"):
        m, sd, _ = summary([r[key] for r in rows])
        ens[f"{key}_mean"], ens[f"{key}_sd"] = m, sd
    for name in names:
        for key in ("peak", "late_mean"):
            d = [r[f"{name}_{key}_deg"] - r[f"serial_{key}_deg"] for r in rows]
            m, sd, se = summary(d)
            ens.update(
                {
                    f"{name}_{key}_difference_mean_deg": m,
                    f"{name}_{key}_difference_sd_deg": sd,
                    f"{name}_{key}_difference_se_deg": se,
                }
            )
            ci95, ci90, verdict = equivalence(d)
            ens.update(
                {
                    f"{name}_{key}_difference_ci95_deg": ci95,
                    f"{name}_{key}_difference_ci90_deg": ci90,
                    f"{name}_{key}_within_0.5deg": verdict,
                }
            )
    ens["note"] = (
        "paired differences (same sample, same frames) over the seeds: mean, sd, standard error "
        "sd/sqrt(n); *_sd of the serial peak is the scatter between realisations; within_0.5deg: "
        "TOST at 5 % (equivalent: the 90 % t interval inside +-0.5 deg; different: the 95 % one outside)"
    )
    return ens


def ensemble_of(paths: list[str]) -> int:
    """The ensemble lines from saved per-test lines of :func:`compare_kernels` (JSON lines, in
    any number of files: the threads kernel's and the backward order's of one test, from
    different sittings, merge by material and seed; a test and solver measured twice with
    different figures is an error). Prints one line per material, for the solvers every one of
    its tests has."""
    tests: dict = {}
    for path in paths:
        for line in Path(path).read_text().splitlines():
            if not line.startswith("{"):
                continue
            d = json.loads(line)
            if "seed" not in d or "serial_peak_deg" not in d:
                continue
            row = tests.setdefault((d["material"], d["seed"]), {})
            for k, v in d.items():
                if k in row and row[k] != v and not k.endswith("_wall_s"):
                    raise SystemExit(f"{path}: {d['material']} seed {d['seed']}: {k} = {v}, earlier {row[k]}")
                row[k] = v
    for shape in sorted({m for m, _ in tests}):
        rows = [tests[k] for k in sorted(tests) if k[0] == shape]
        names = [n for n in ("threads", "serial_backward") if all(f"{n}_peak_deg" in r for r in rows)]
        if len(rows) > 1:
            print(json.dumps(ensemble(shape, rows, names)), flush=True)
    return 0


def compare_kernels(args) -> int:
    """The frictional response of the parallel solver: every complete Tab. II run of the store
    (the serial kernel's; every seed of each material: ``workflows/tab2_ensemble.toml`` writes
    five) run again from its frame 0 with the threads kernel, frame for frame; the peak friction
    angle asin(max (σ1−σ3)/(σ1+σ3)) and the mean over the last half of the strain, for both. Where
    the store holds several seeds of a material, a last line per material gives the ensemble: the
    mean of the paired differences, its standard error, and the seeds' own scatter of the peak."""
    import math

    import numpy as np

    from gkin.core import config
    from gkin.engines.cd import ContactDynamics
    from gkin.engines.shared import backend
    from gkin.engines.shared.biaxial import BiaxialTest
    from gkin.store import open_store

    backend.init("cpu", args.threads, "f64")
    store = open_store(args.store, mode="r")

    class Frames(list):
        def begin(self, grains, reference):
            pass

        def write_frame(self, frame):
            self.append(frame)

    def angles(stress, ea):
        s = -np.asarray(stress)
        q = (s[:, 1, 1] - s[:, 0, 0]) / (s[:, 1, 1] + s[:, 0, 0])
        late = np.asarray(ea) >= 0.5 * float(np.max(ea))
        return math.degrees(math.asin(float(q.max()))), math.degrees(math.asin(float(q[late].mean())))

    def runs_of(shape):
        """(seed, configuration, run) of every complete main run of this material in the store."""
        base = config.to_dict(config.load(ROOT / "configs" / f"cd_tab2_{shape}.toml"))
        found = []
        for run in store.runs():
            seed = run.params.get("seed")
            if run.parent is not None or not run.complete or seed is None:
                continue
            cfg = config.from_dict({**base, "seed": seed})
            if cfg.run_id() == run.id and (args.seeds is None or int(seed) in args.seeds):
                found.append((int(seed), cfg, run))
        return sorted(found, key=lambda t: t[0])

    names = ([] if args.reference_only else ["threads"]) + (
        ["serial_backward"] if args.reference_order or args.reference_only else []
    )
    for shape in args.shapes:
        found = runs_of(shape)
        if not found:
            print(json.dumps({"shape": shape, "skipped": "no complete run in the store"}))
            continue
        rows = []
        for seed, cfg, run in found:
            raw = config.to_dict(cfg)
            raw["backend"] = {"threads": args.threads}
            ea = run.series("axial_strain")
            ser = angles(run.series("stress")[1:], ea[1:])
            out = {
                "engine": "cd",
                "shape": cfg.sample.shape,
                "material": shape,
                "seed": seed,
                "run_id": run.id,
                "n": cfg.sample.n_grains,
                "threads": args.threads,
                "axial_strain": round(float(ea[-1]), 4),
                "frames": run.n_frames,
                "serial_peak_deg": round(ser[0], 2),
                "serial_late_mean_deg": round(ser[1], 2),
            }
            # the threads kernel; and, the scale of what a sweep order alone changes, the serial
            # kernel sweeping backward
            for name, kernel, order in (
                ("threads", "threads", cfg.cd.sweep_order),
                ("serial_backward", "serial", "backward"),
            ):
                if name not in names:
                    continue
                ContactDynamics.FORCE_KERNEL = kernel
                t = BiaxialTest(config.from_dict({**raw, "cd": {**raw["cd"], "sweep_order": order}}))
                t.restore(run.grains(), run.attrs["reference"], run.state(0))
                t.sys.set_condition(cfg.compression.condition)
                frames = Frames()
                t0 = time.perf_counter()
                t.run_frames(frames, run.n_frames - 1, t.steps_per_frame(cfg.compression.frame_every), {})
                el = time.perf_counter() - t0
                t.release()
                par = angles([f.stress for f in frames[1:]], ea[1:])
                out.update(
                    {
                        f"{name}_peak_deg": round(par[0], 2),
                        f"{name}_peak_difference_deg": round(par[0] - ser[0], 2),
                        f"{name}_late_mean_deg": round(par[1], 2),
                        f"{name}_wall_s": round(el, 1),
                    }
                )
            rows.append(out)
            print(json.dumps(out), flush=True)
        if len(rows) > 1:
            print(json.dumps(ensemble(shape, rows, names)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
