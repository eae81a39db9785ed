"""DEM throughput on the peer's problem (../shared/peers/lammps_bench), one JSON object per line.

Problem (the LAMMPS harness's): N disks, diameters U[1.8, 2.2] mm, density 2650, unit thickness,
contact stiffnesses kn = kt = 1e8 N/m (LAMMPS' convention, i.e. ``stiffness_convention =
"contact"``), μ = 0.3, local damping 0.7, dt = 1e-6 s, packed at 100 kPa (φ ≈ 0.81), then timed
steps of biaxial compression (top platen 0.01 m/s, lateral stress 100 kPa). gkin uses its four
walls where LAMMPS uses a periodic cell (walls touch O(√N) grains: the pair loop dominates both).

Packings: N = 2500 is generated and compacted by gkin (``gkin.engines.shared.preparation``) once and
cached under ~/.cache/gkin-bench; a larger N (a multiple of 2500) tiles that packing on a grid
inside one box of four walls (the seams are contacts at zero overlap): a dense sample of the same
φ and coordination without an hour of preparation at 1e5 grains.

Only the stepping loop is timed: kernels are compiled and the packing restored before the clock
starts. Each figure is the best of ``--reps`` timed advances (default 3) in one process, with the
spread; each (N, threads, kernel) runs in its own process (one ``ti.init`` per process). The
peer (LAMMPS, 1 thread, ``../shared/peers/lammps_bench/run.sh``) runs in the same sitting, from
this process tree, ``--reps`` times, for N ≤ ``--peer-max-n``. Usage::

    python benchmarks/dem.py                       # N = 2500, 20000, 100000; 1 and all threads
    python benchmarks/dem.py --n 2500 --threads 1 --steps 20000
    python benchmarks/dem.py --no-peer             # gkin only
    python benchmarks/dem.py --tab1                # also the wall time of the Tab. I test to 20 %
    python benchmarks/dem.py --interleaved 3 --n 2500 20000 100000   # like for like, ABAB, medians

Kernels: ``serial`` is one serialized many-step launch (the engine's choice on one thread, and
below ``DEM.PARALLEL_MIN_GRAINS`` grains); ``slabs`` runs persistent threads, one a band of cells,
many steps a launch (the choice from that size with several threads); ``parallel`` is one launch
per step of per-grain parallel loops (always on a GPU). With several threads all three are
measured, and the last lines give each N's speed-up over one thread and the crossover.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time

TILE = 2500
HERE = os.path.dirname(os.path.abspath(__file__))
PEER = os.path.join(HERE, "..", "..", "shared", "peers", "lammps_bench", "run.sh")


def _config(n: int, threads: int, arch: str = "cpu"):
    from gkin.core import config

    return config.from_dict(
        {
            "seed": 12345,
            "sample": {"n_grains": n, "d_min": 1.8e-3, "d_max": 2.2e-3, "density": 2650.0},
            "contact": {
                "stiffness_convention": "contact",
                "kn": 1e8,
                "ks": 1e8,
                "wall_kn": 1e8,
                "wall_ks": 1e8,
                "friction": 0.3,
                "local_damping": 0.7,
            },
            "time": {"dt": 1e-6, "skin": 0.1},
            "consolidation": {"stress": 1e5, "equilibrium_ratio": 1e-2, "check_every": 5000},
            "compression": {"velocity": 0.01, "lateral_stress": 1e5},
            "backend": {"threads": threads, "arch": arch},
        }
    )


def _cache(n: int) -> str:
    d = os.path.join(os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "gkin-bench")
    os.makedirs(d, exist_ok=True)
    return os.path.join(d, f"packing_v2_N{n}_s12345.pkl")  # v2: the random gas, isotropic compaction


def prepare(n: int) -> dict:
    """Generate and consolidate (one thread), cache the consolidated state (untimed)."""
    import pickle

    from gkin.engines.shared import backend

    backend.init("cpu", 1, "f64")
    from gkin.engines.shared.biaxial import BiaxialTest

    bt = BiaxialTest(_config(n, 1))
    t = time.perf_counter()
    bt.prepare()  # the random gas, compacted isotropically to 100 kPa (gkin.engines.shared.preparation)
    state = bt.frame().as_dict()
    with open(_cache(n), "wb") as f:
        pickle.dump(
            {
                "grains": bt.grain_arrays(),
                "reference": bt.reference.as_dict(),
                "state": state,
                "prep_s": time.perf_counter() - t,
            },
            f,
        )
    bt.release()
    return {"prepared": n}


def tiled(pk: dict, m: int) -> dict:
    """``m`` copies of the packing ``pk`` on an nx × ny grid in one box (ids tile by tile)."""
    import numpy as np

    if m == 1:
        return pk
    nx = max(1, int(round((2.0 * m) ** 0.5)))
    while m % nx:
        nx -= 1
    ny = m // nx
    st = pk["state"]
    L, R, B, T = (float(v) for v in st["walls"])
    W, H = R - L, T - B
    n = len(st["position"])
    shift = np.array([[W * (k % nx), H * (k // nx)] for k in range(m)])
    grains = {k: np.tile(np.asarray(v), (m,) + (1,) * (np.ndim(v) - 1)) for k, v in pk["grains"].items()}
    c = st["contacts"]
    off = np.repeat(np.arange(m) * n, len(c["pair"]))[:, None]
    contacts = {k: np.tile(np.asarray(v), (m, 1) if np.ndim(v) == 2 else m) for k, v in c.items()}
    contacts["pair"] = contacts["pair"] + off
    contacts["point"] = contacts["point"] + np.repeat(shift, len(c["pair"]), axis=0)
    wc = {k: np.asarray(v)[:0] for k, v in st["wall_contacts"].items()}
    walls = np.array([L, L + nx * W, B, B + ny * H])
    state = dict(
        st,
        walls=walls,
        wall_force=np.zeros(4),
        wall_velocity=np.zeros(4),
        contacts=contacts,
        wall_contacts=wc,
        position=(np.asarray(st["position"])[None] + shift[:, None]).reshape(-1, 2),
        velocity=np.tile(np.asarray(st["velocity"]), (m, 1)),
        rotation=np.tile(np.asarray(st["rotation"]), m),
        spin=np.tile(np.asarray(st["spin"]), m),
    )
    Wt, Ht = nx * W, ny * H
    region = [L - 0.05 * Wt, B - 0.05 * Ht, L + 1.05 * Wt, B + 1.05 * Ht]
    ref = dict(pk["reference"], width=Wt, height=Ht, region=region)
    return {"grains": grains, "reference": ref, "state": state, "prep_s": pk["prep_s"]}


def packing(n: int) -> dict:
    import pickle

    if n % TILE:
        raise SystemExit(f"--n {n}: must be a multiple of {TILE} (larger packings tile the {TILE}-grain one)")
    with open(_cache(TILE), "rb") as f:
        return tiled(pickle.load(f), n // TILE)


def measure(n: int, threads: int, steps: int, kernel: str, reps: int, arch: str) -> dict:
    from gkin.engines.shared import backend

    backend.init(arch, threads, "f64")
    from gkin.engines.dem import DEM
    from gkin.engines.shared.biaxial import BiaxialTest

    auto = DEM.kernel_for(n, threads)
    DEM.FORCE_KERNEL = kernel
    pk = packing(n)
    bt = BiaxialTest(_config(n, threads, arch))
    bt.restore(pk["grains"], pk["reference"], pk["state"])
    w = bt.sys.wall_state().position
    area = (w[1] - w[0]) * (w[3] - w[2])
    phi = float((3.141592653589793 * bt.grains.radius**2).sum() / area)
    sys_ = bt.sys
    assert sys_.kernel == kernel
    sys_.advance(20, diagnostics=False)  # compile the stepping kernels before the clock starts
    rates = []
    r0 = sys_.diagnostics()["rebuilds"]
    for _ in range(reps):
        t = time.perf_counter()
        sys_.advance(steps, diagnostics=True)
        rates.append(n * steps / (time.perf_counter() - t))
    d = sys_.diagnostics()
    pairs = sys_.n_pairs()
    bt.release()
    best = max(rates)
    ns = 1e9 / best
    if kernel == "serial":
        limit = (
            "one serialized launch for all steps (no launch cost); the pair loop: a square root and "
            f"a division per contact, {ns:.0f} ns a grain-step (22 ns at 2500 grains, 34 ns at 20000 in "
            "benchmarks/log/2026-12-15_to_18.md's sitting); what grows with N is not the data's size (96 B more a grain at 2500 "
            "cost 4 %) nor the rows' length: likeliest the branches on each pair's contact, whose pattern "
            "repeats every step and is learnt at small N (the force pass is one flat loop over a block's "
            "pairs, without the per-grain loop exit: 1.04-1.12x from 10000 to 40000 grains; no PMU here "
            "to count mispredictions)"
        )
    else:
        per_step_us = 1e6 * n / best
        if kernel == "slabs":
            limit = (
                f"persistent threads, one launch for the steps between two list rebuilds: a slab of cells a "
                f"thread (the serial pass within), two spin barriers a step, thread 0 alone moving the slabs' "
                f"boundary grains and the walls ({per_step_us:.0f} µs a step); the list rebuild is one "
                "thread's"
            )
        else:
            limit = (
                f"one launch a step of two parallel loops, forces then gather-and-move ({per_step_us:.0f} µs a "
                "step, ~85 µs a dispatch on this CPU): built for a GPU; on a CPU the reactions' buffer and "
                "the gather cost memory traffic the serial pass does not have"
            )
    return {
        "engine": "dem",
        "n": n,
        "threads": threads,
        "arch": arch,
        "kernel": kernel,
        "engine_default_kernel": auto,
        "engine_switches_at_n": DEM.PARALLEL_MIN_GRAINS,
        "steps": steps,
        "reps": reps,
        "particle_steps_per_s": best,
        "spread": [min(rates), max(rates)],
        "contacts": d["n_contacts"],
        "verlet_pairs": pairs,
        "rebuilds": d["rebuilds"] - r0,
        "packing_fraction": round(phi, 4),
        "limited_by": limit,
    }


def peer(n: int, steps: int, reps: int, servo: int = 0) -> dict:
    """LAMMPS gran/hooke/history on one thread, ``reps`` runs (its packing cached, untimed);
    ``servo`` 0: the fixed periodic cell (like for like), 1: the cell servoed every step."""
    rates, err = [], None
    for _ in range(reps):
        env = dict(os.environ, N=str(n), NSTEPS=str(steps), OMP_NUM_THREADS="1", SERVO=str(servo))
        out = subprocess.run(["bash", PEER], capture_output=True, text=True, env=env)
        m = re.search(r"particle_steps_per_s=([0-9.eE+-]+)", out.stdout)
        if out.returncode != 0 or not m:
            err = (out.stderr.strip().splitlines() or ["no output"])[-1]
            break
        rates.append(float(m.group(1)))
    if not rates:
        return {"peer": "lammps", "n": n, "error": err}
    return {
        "peer": "lammps gran/hooke/history, 1 thread",
        "servo": servo,
        "n": n,
        "steps": steps,
        "reps": len(rates),
        "particle_steps_per_s": max(rates),
        "spread": [min(rates), max(rates)],
    }


def interleaved(ns: list[int], rounds: int, threads: int) -> None:
    """Like for like, ABAB: per round and N, gkin's serial kernel on one thread (one process, best
    of 3 advances), LAMMPS with the fixed cell (SERVO=0) and with its servo (SERVO=1), one run
    each; at N ≥ 1e5 instead one thread against ``threads`` (the engine's slab kernel), each in
    its own process. Prints every round, then per comparison the median of the rounds' ratios
    with their range, and the best of each side."""
    import statistics

    ratios: dict[tuple, list] = {}
    best: dict[tuple, float] = {}
    for k in range(rounds):
        for n in ns:
            steps = max(100, int(round(5e7 / n)))
            if n >= 100000:
                sides = {
                    "one thread": ["--threads", "1", "--kernel", "serial"],
                    f"{threads} threads": ["--threads", str(threads), "--kernel", "slabs"],
                }
                got = {}
                for name, extra in sides.items():
                    r = _child(["--n", str(n), "--steps", str(steps), "--reps", "3", *extra])
                    got[name] = r.get("particle_steps_per_s", float("nan"))
                pairs = [(f"{threads} threads / one thread", got[f"{threads} threads"], got["one thread"])]
            else:
                r = _child(
                    ["--n", str(n), "--threads", "1", "--steps", str(steps), "--kernel", "serial", "--reps", "3"]
                )
                got = {"gkin": r.get("particle_steps_per_s", float("nan"))}
                for servo in (0, 1):
                    pr = peer(n, steps, 1, servo)
                    got[f"lammps servo={servo}"] = pr.get("particle_steps_per_s", float("nan"))
                pairs = [(f"gkin / lammps servo={sv}", got["gkin"], got[f"lammps servo={sv}"]) for sv in (0, 1)]
            print(json.dumps({"round": k + 1, "n": n, "steps": steps, **got}), flush=True)
            for name, a_, b_ in pairs:
                ratios.setdefault((n, name), []).append(a_ / b_)
            for name, v in got.items():
                best[(n, name)] = max(best.get((n, name), 0.0), v)
    for (n, name), rs in ratios.items():
        print(
            json.dumps(
                {
                    "n": n,
                    "ratio": name,
                    "rounds": len(rs),
                    "median": round(statistics.median(rs), 3),
                    "range": [round(min(rs), 3), round(max(rs), 3)],
                    "best": {k: v for (m, k), v in best.items() if m == n},
                }
            ),
            flush=True,
        )


def tab1_wall_time() -> dict:
    import tempfile

    from gkin.core import config
    from gkin.study import execute

    cfg = config.load(os.path.join(HERE, "..", "configs", "pfc2d_tab1.toml"))
    with tempfile.TemporaryDirectory() as d:
        t = time.perf_counter()
        res = execute.run(cfg, os.path.join(d, "tab1.zarr"))
        el = time.perf_counter() - t
    tm = res.timings
    return {
        "benchmark": "tab1_to_20pct",
        "n": 2500,
        "threads": 1,
        "wall_s": round(el, 1),
        "consolidate_s": round(tm["consolidate_s"], 1),
        "compress_s": round(tm["compress_s"], 1),
        "steps": tm["steps"],
        "particle_steps_per_s": 2500 * tm["steps"] / el,
    }


def _child(args: list[str]) -> dict:
    out = subprocess.run([sys.executable, __file__, "--child", *args], capture_output=True, text=True)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("{")]
    if out.returncode != 0 or not lines:
        return {"args": args, "error": (out.stderr.strip().splitlines() or ["no output"])[-1]}
    return json.loads(lines[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, nargs="*", default=[2500, 20000, 100000], help="grain counts (multiples of 2500)")
    ap.add_argument("--threads", type=int, nargs="*", default=None, help="thread counts (default: 1 and all cores)")
    ap.add_argument(
        "--steps",
        type=int,
        default=None,
        help="timed steps a repetition (default: 5e7 / N, at least 100; 2000 on a GPU)",
    )
    ap.add_argument("--reps", type=int, default=3, help="timed repetitions a figure (the best is reported)")
    ap.add_argument("--arch", default="cpu", choices=("cpu", "gpu"))
    ap.add_argument("--no-peer", action="store_true", help="do not run the LAMMPS peer")
    ap.add_argument("--peer-max-n", type=int, default=20000, help="largest N the peer runs at")
    ap.add_argument("--tab1", action="store_true", help="also time the Tab. I test to 20 %% strain")
    ap.add_argument(
        "--interleaved",
        type=int,
        default=0,
        metavar="ROUNDS",
        help="like for like, ABAB over ROUNDS rounds: gkin and LAMMPS SERVO=0 / SERVO=1 at N < 1e5, "
        "one thread and all threads at N >= 1e5; medians of the rounds' ratios",
    )
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--prepare", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--kernel", default="serial", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        if a.prepare:
            res = prepare(a.n[0])
        elif a.n == [0]:
            res = tab1_wall_time()
        else:
            res = measure(a.n[0], a.threads[0], a.steps, a.kernel, a.reps, a.arch)
        print(json.dumps(res), flush=True)
        return
    threads = a.threads or ([1] if a.arch == "gpu" else sorted({1, os.cpu_count() or 1}))
    if not os.path.exists(_cache(TILE)):
        subprocess.run(
            [sys.executable, __file__, "--child", "--prepare", "--n", str(TILE)], check=True, capture_output=True
        )
    if a.interleaved:
        interleaved(a.n, a.interleaved, max(threads))
        return
    rates = {}
    switch = None
    for n in a.n:
        # on a GPU enough steps for the neighbour list's rebuilds to count (one every ~1000 steps here)
        steps = a.steps or (2000 if a.arch == "gpu" else max(100, int(round(5e7 / n))))
        pr = None
        if not a.no_peer and a.arch == "cpu" and n <= a.peer_max_n:
            pr = peer(n, steps, a.reps)
        for t in threads:
            kernels = ["parallel"] if a.arch == "gpu" else (["serial"] if t == 1 else ["serial", "slabs", "parallel"])
            for k in kernels:
                r = _child(
                    [
                        "--n",
                        str(n),
                        "--threads",
                        str(t),
                        "--steps",
                        str(steps),
                        "--kernel",
                        k,
                        "--reps",
                        str(a.reps),
                        "--arch",
                        a.arch,
                    ]
                )
                if pr is not None and "particle_steps_per_s" in pr and "particle_steps_per_s" in r:
                    r["peer"] = pr["peer"]
                    r["peer_particle_steps_per_s"] = pr["particle_steps_per_s"]
                    r["peer_spread"] = pr["spread"]
                    r["ratio_to_peer"] = round(r["particle_steps_per_s"] / pr["particle_steps_per_s"], 2)
                elif pr is not None:
                    r["peer_error"] = pr.get("error")
                print(json.dumps(r), flush=True)
                if "particle_steps_per_s" in r:
                    rates[(n, t, k)] = r["particle_steps_per_s"]
                    switch = r["engine_switches_at_n"]
    if a.arch == "cpu" and max(threads) > 1:
        tmax = max(threads)
        for n in a.n:
            one = rates.get((n, 1, "serial"))
            if one:
                print(
                    json.dumps(
                        {
                            "scaling": "dem",
                            "n": n,
                            "threads": tmax,
                            **{
                                f"{k}_over_one_thread": round(rates[(n, tmax, k)] / one, 2)
                                for k in ("serial", "slabs", "parallel")
                                if (n, tmax, k) in rates
                            },
                        }
                    ),
                    flush=True,
                )
        pays = [
            n
            for n in sorted(a.n)
            if (n, tmax, "slabs") in rates
            and (n, 1, "serial") in rates
            and rates[(n, tmax, "slabs")] > rates[(n, 1, "serial")]
        ]
        print(
            json.dumps(
                {
                    "crossover": "dem",
                    "threads": tmax,
                    "kernel": "slabs",
                    "pays_from_n": pays[0] if pays else None,
                    "measured_n": sorted(a.n),
                    "engine_switches_at_n": switch,
                }
            ),
            flush=True,
        )
    if a.tab1:
        print(json.dumps(_child(["--n", "0"])), flush=True)


if __name__ == "__main__":
    main()
