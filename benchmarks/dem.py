"""DEM throughput on the peer's problem (../shared/peers/lammps_bench), one JSON object per line.

Problem (the LAMMPS harness's): N disks, diameters U[1.8, 2.2] mm, density 2650, unit thickness,
contact stiffnesses kn = kt = 1e8 N/m (LAMMPS' convention, i.e. ``stiffness_convention =
"contact"``), μ = 0.3, local damping 0.7, dt = 1e-6 s, packed at 100 kPa (φ ≈ 0.8), then timed
steps of biaxial compression (top platen 0.01 m/s, lateral stress 100 kPa). gkin uses its four
walls where LAMMPS uses a periodic cell (walls touch O(√N) grains: the pair loop dominates both).

Only the stepping loop is timed: kernels are compiled and the packing made before the clock
starts. Usage::

    python benchmarks/dem.py                 # N = 2500 and 20000, 1 thread and all threads
    python benchmarks/dem.py --n 2500 --threads 1 --steps 20000
    python benchmarks/dem.py --tab1          # also the wall time of the Tab. I test to 20 %

Each (N, threads) pair runs in its own process (one ``ti.init`` per process), from a packing
generated and consolidated once on one thread and cached under ~/.cache/gkin-bench.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time


def _config(n: int, threads: int):
    from gkin import config

    return config.from_dict({
        "seed": 12345,
        "sample": {"n_grains": n, "d_min": 1.8e-3, "d_max": 2.2e-3, "density": 2650.0},
        "contact": {"stiffness_convention": "contact", "kn": 1e8, "ks": 1e8, "wall_kn": 1e8,
                    "wall_ks": 1e8, "friction": 0.3, "local_damping": 0.7},
        "time": {"dt": 1e-6, "skin": 0.1},
        "consolidation": {"stress": 1e5, "equilibrium_ratio": 1e-2, "check_every": 5000},
        "compression": {"velocity": 0.01, "lateral_stress": 1e5},
        "backend": {"threads": threads},
    })


def _cache(n: int) -> str:
    d = os.path.join(os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "gkin-bench")
    os.makedirs(d, exist_ok=True)
    return os.path.join(d, f"packing_v2_N{n}_s12345.pkl")  # v2: the random gas, isotropic compaction


def prepare(n: int) -> dict:
    """Generate and consolidate (one thread), cache the consolidated state (untimed)."""
    import pickle

    from gkin.engines import backend

    backend.init("cpu", 1, "f64")
    from gkin.engines.biaxial import BiaxialTest

    bt = BiaxialTest(_config(n, 1))
    t = time.perf_counter()
    bt.prepare()  # the random gas, compacted isotropically to 100 kPa (gkin.engines.preparation)
    state = bt.frame().as_dict()
    with open(_cache(n), "wb") as f:
        pickle.dump({"grains": bt.grain_arrays(), "reference": bt.reference.as_dict(), "state": state,
                     "prep_s": time.perf_counter() - t}, f)
    bt.release()
    return {"prepared": n}


def measure(n: int, threads: int, steps: int) -> dict:
    import pickle

    from gkin.engines import backend

    backend.init("cpu", threads, "f64")
    from gkin.engines.biaxial import BiaxialTest

    with open(_cache(n), "rb") as f:
        pk = pickle.load(f)
    bt = BiaxialTest(_config(n, threads))
    bt.restore(pk["grains"], pk["reference"], pk["state"])
    w = bt.sys.wall_state()["pos"]
    area = (w[1] - w[0]) * (w[3] - w[2])
    phi = float((3.141592653589793 * bt.grains.radius**2).sum() / area)
    sys_ = bt.sys
    sys_.advance(10, diagnostics=False)  # compile the stepping kernel before the clock starts
    r0 = sys_.diagnostics()["rebuilds"]
    t = time.perf_counter()
    sys_.advance(steps, diagnostics=True)
    el = time.perf_counter() - t
    d = sys_.diagnostics()
    pairs = sys_.n_pairs()
    bt.release()
    ns = 1e9 * el / (n * steps)
    limit = ("one serialized kernel for all steps: no launch cost; bound by the pair loop (a square "
             f"root and a division per contact: {ns:.0f} ns per grain-step)" if threads == 1 else
             "one parallel kernel launch per step (5 offloaded tasks, each a thread-pool dispatch of "
             "~100 µs here) plus float atomics on forces: launch-bound below ~1e5 grains on the CPU")
    return {"engine": "dem", "n": n, "threads": threads, "steps": steps, "dt": 1e-6,
            "particle_steps_per_s": n * steps / el, "loop_s": round(el, 3),
            "contacts": d["n_contacts"], "verlet_pairs": pairs, "rebuilds": d["rebuilds"] - r0,
            "packing_fraction": round(phi, 4), "prep_s": round(pk["prep_s"], 1), "limited_by": limit}


def tab1_wall_time() -> dict:
    from gkin import config, runs
    import tempfile

    here = os.path.dirname(os.path.abspath(__file__))
    cfg = config.load(os.path.join(here, "..", "configs", "pfc2d_tab1.toml"))
    with tempfile.TemporaryDirectory() as d:
        t = time.perf_counter()
        res = runs.execute(cfg, os.path.join(d, "tab1.zarr"))
        el = time.perf_counter() - t
    tm = res.timings
    return {"benchmark": "tab1_to_20pct", "n": 2500, "threads": 1, "wall_s": round(el, 1),
            "consolidate_s": round(tm["consolidate_s"], 1), "compress_s": round(tm["compress_s"], 1),
            "steps": tm["steps"], "particle_steps_per_s": 2500 * tm["steps"] / el}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, nargs="*", default=[2500, 20000])
    ap.add_argument("--threads", type=int, nargs="*", default=None)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--tab1", action="store_true", help="also time the Tab. I test to 20 %% strain")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--prepare", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        if a.prepare:
            print(json.dumps(prepare(a.n[0])), flush=True)
        elif a.n == [0]:
            print(json.dumps(tab1_wall_time()), flush=True)
        else:
            print(json.dumps(measure(a.n[0], a.threads[0], a.steps)), flush=True)
        return
    threads = a.threads or sorted({1, os.cpu_count() or 1})
    for n in a.n:
        if not os.path.exists(_cache(n)):
            subprocess.run([sys.executable, __file__, "--child", "--prepare", "--n", str(n)], check=True,
                           capture_output=True)
    jobs = [(n, t) for n in a.n for t in threads]
    if a.tab1:
        jobs.append((0, 1))
    for n, t in jobs:
        cmd = [sys.executable, __file__, "--child", "--n", str(n), "--threads", str(t), "--steps", str(a.steps)]
        out = subprocess.run(cmd, capture_output=True, text=True)
        lines = [l for l in out.stdout.splitlines() if l.startswith("{")]
        if out.returncode != 0 or not lines:
            print(json.dumps({"n": n, "threads": t, "error": out.stderr.strip().splitlines()[-1:]}), flush=True)
        else:
            print(lines[-1], flush=True)
    print(json.dumps({"peer": "LAMMPS gran/hooke/history, 1 thread, this machine (../shared/peers/lammps_bench/RESULTS.md)",
                      "n2500_particle_steps_per_s": 1.11e7, "n20000_particle_steps_per_s": 8.67e6}))


if __name__ == "__main__":
    main()
