"""Contact dynamics against Chipmunk2D to equal accuracy: the time each needs to reach the same answer.

The scene is gkin's own Tab. II sample (frame 0 of ``configs/cd_tab2_{disks,polygons}.toml``,
from ``--store`` or the benchmarks' cache, as ``benchmarks/cd.py`` takes it): the same grains,
orientations, walls, wall mass (0.1 of the grains'), friction (0.3, walls 0), σ₃ = 10 kPa, top
wall at 0.01 m/s, h = 1e-4 s. Chipmunk's scene is built from it by ``cd_peer_pymunk.py`` in the
pymunk peer's environment. Both run ``--steps`` steps of compression from that state (after 5
untimed ones) and report the wall forces averaged over the last ``--window`` steps.

The answer: (a) force balance, |F_top − F_bottom| over their mean ≤ ``--balance`` (1e-3); (b)
the stress ratio σ_yy/σ_xx within ``--ratio`` (1 %) of gkin's solution at tolerance 1.666e-5 (the
reference, up to 20000 sweeps a step). Each engine is given what it needs: gkin the loosest NLGS
tolerance of 1.666e-3, 1.666e-4 that meets both; Chipmunk the fewest iterations of 10 … 3200 that
do. Then the two chosen settings run interleaved (ABAB) ``--reps`` times; time-to-answer is the
best of each, with the spread. An engine that meets the answer with none of its settings is
printed so, with its closest.

    bash ../shared/peers/pymunk_cd/run.sh        # once: the peer's environment
    python benchmarks/cd_peer.py --store out/rotation.zarr [--shapes disks polygons]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
PEER_PY = (
    Path(os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")))
    / "gkin-peers"
    / "pymunk-venv"
    / "bin"
    / "python"
)
TOLERANCES = (1.666e-3, 1.666e-4)
ITERATIONS = (10, 25, 50, 100, 200, 400, 800, 1600, 3200)
REFERENCE_TOLERANCE = 1.666e-5  # with REFERENCE_MAX_ITERATIONS sweeps allowed a step (1e-6: > 4 min for 500 steps)
REFERENCE_MAX_ITERATIONS = 20000


def measures(F, W, H) -> dict:
    """Balance and stress ratio from wall forces (left, right, bottom, top) and the box."""
    F = np.asarray(F, dtype=float)
    bal = abs(F[3] - F[2]) / (0.5 * (F[2] + F[3]))
    ratio = (0.5 * (F[2] + F[3]) / W) / (0.5 * (F[0] + F[1]) / H)
    return {"balance": float(bal), "stress_ratio": float(ratio)}


def gkin_child(shape: str, store: str, tolerance: float, steps: int, window: int) -> dict:
    """One gkin measurement in its own process (one ti.init a process)."""
    out = subprocess.run(
        [
            sys.executable,
            __file__,
            "--child",
            shape,
            "--store",
            store,
            "--tolerance",
            str(tolerance),
            "--steps",
            str(steps),
            "--window",
            str(window),
        ],
        capture_output=True,
        text=True,
    )
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("{")]
    if out.returncode != 0 or not lines:
        return {"error": (out.stderr.strip().splitlines() or ["no output"])[-1]}
    return json.loads(lines[-1])


def gkin_measure(shape: str, store: str, tolerance: float, steps: int, window: int) -> dict:
    sys.path.insert(0, str(HERE))
    from cd import sample  # benchmarks/cd.py: the Tab. II sample

    from gkin.engines.shared import backend

    backend.init("cpu", 1, "f64")
    import dataclasses

    from gkin.engines.shared.biaxial import BiaxialTest

    cfg, grains, reference, state = sample(shape, store)
    most = REFERENCE_MAX_ITERATIONS if tolerance <= REFERENCE_TOLERANCE else cfg.cd.max_iterations
    cfg = dataclasses.replace(
        cfg, cd=dataclasses.replace(cfg.cd, tolerance=tolerance, average_steps=window, max_iterations=most)
    )
    test = BiaxialTest(cfg)
    test.restore(grains, reference, state)
    test.sys.set_condition(cfg.compression.condition)
    test.sys.advance(5)  # compile, warm start (the peer takes 5 untimed steps too)
    t = time.perf_counter()
    d = test.sys.advance(steps)
    el = time.perf_counter() - t
    w = test.sys.wall_state()
    p = w.position
    W, H = float(p[1] - p[0]), float(p[3] - p[2])
    res = {
        "engine": "gkin",
        "tolerance": tolerance,
        "steps": steps,
        "time_s": el,
        "wall_force": list(map(float, w.force)),
        "width": W,
        "height": H,
        "sweeps_per_step": float(d["mean_iterations"]),
        "unconverged_steps": int(d["unconverged_steps"]),
    }
    test.release()
    return res


def write_sample(shape: str, store: str, path: str) -> None:
    sys.path.insert(0, str(HERE))
    from cd import sample

    cfg, grains, reference, state = sample(shape, store)
    extra = {}
    if "vertices" in grains:
        extra = {"vertices": np.asarray(grains["vertices"]), "n_vertices": np.asarray(grains["n_vertices"])}
    np.savez(
        path,
        position=np.asarray(state["position"]),
        rotation=np.asarray(state["rotation"]),
        radius=np.asarray(grains["radius"]),
        walls=np.asarray(state["walls"]),
        dt=cfg.cd.dt,
        wall_mass=cfg.cd.wall_mass,
        friction=cfg.contact.friction,
        lateral_stress=cfg.compression.lateral_stress,
        wall_speed=cfg.compression.velocity,
        density=cfg.sample.density,
        thickness=cfg.sample.thickness,
        **extra,
    )


def peer_measure(npz: str, iterations: int, steps: int, window: int) -> dict:
    out = subprocess.run(
        [
            str(PEER_PY),
            str(HERE / "cd_peer_pymunk.py"),
            npz,
            "--iterations",
            str(iterations),
            "--steps",
            str(steps),
            "--window",
            str(window),
        ],
        capture_output=True,
        text=True,
        env=dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1"),
    )
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("{")]
    if out.returncode != 0 or not lines:
        return {"error": (out.stderr.strip().splitlines() or ["no output"])[-1]}
    return json.loads(lines[-1])


def judged(r: dict, ref_ratio: float, a) -> dict:
    m = measures(r["wall_force"], r["width"], r["height"])
    m["ratio_error"] = abs(m["stress_ratio"] / ref_ratio - 1.0)
    m["answer"] = m["balance"] <= a.balance and m["ratio_error"] <= a.ratio
    return {**r, **m}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", default=str(ROOT / "out" / "rotation.zarr"))
    ap.add_argument("--shapes", nargs="*", default=["disks", "polygons"], choices=("disks", "polygons"))
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--window", type=int, default=100)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--balance", type=float, default=1e-3)
    ap.add_argument("--ratio", type=float, default=0.01)
    ap.add_argument(
        "--iterations",
        type=int,
        nargs="*",
        default=list(ITERATIONS),
        help="Chipmunk's iteration counts to try, fewest first",
    )
    ap.add_argument(
        "--tolerances",
        type=float,
        nargs="*",
        default=list(TOLERANCES),
        help="gkin's NLGS tolerances to try, loosest first",
    )
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--tolerance", type=float, default=None, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        print(json.dumps(gkin_measure(a.child, a.store, a.tolerance, a.steps, a.window)), flush=True)
        return 0
    if not PEER_PY.exists():
        print(json.dumps({"error": f"no pymunk environment at {PEER_PY}: run ../shared/peers/pymunk_cd/run.sh once"}))
        return 1
    for shape in a.shapes:
        with tempfile.TemporaryDirectory() as tmp:
            npz = os.path.join(tmp, f"{shape}.npz")
            write_sample(shape, a.store, npz)
            ref = gkin_child(shape, a.store, REFERENCE_TOLERANCE, a.steps, a.window)
            if "error" in ref:
                print(json.dumps({"shape": shape, "reference_error": ref["error"]}))
                continue
            ref_ratio = measures(ref["wall_force"], ref["width"], ref["height"])["stress_ratio"]
            print(json.dumps({"shape": shape, "reference": judged(ref, ref_ratio, a)}), flush=True)
            chosen = {}
            for tol in a.tolerances:  # the loosest tolerance that gives the answer
                r = judged(gkin_child(shape, a.store, tol, a.steps, a.window), ref_ratio, a)
                print(json.dumps({"shape": shape, "search": r}), flush=True)
                if r["answer"]:
                    chosen["gkin"] = tol
                    break
            for it in a.iterations:  # the fewest iterations that do
                r = peer_measure(npz, it, a.steps, a.window)
                if "error" in r:
                    print(json.dumps({"shape": shape, "peer_error": r["error"]}))
                    break
                r = judged(r, ref_ratio, a)
                print(json.dumps({"shape": shape, "search": r}), flush=True)
                if r["answer"]:
                    chosen["pymunk"] = it
                    break
            times = {k: [] for k in chosen}
            for _ in range(a.reps if len(chosen) == 2 else 0):  # ABAB
                times["gkin"].append(gkin_child(shape, a.store, chosen["gkin"], a.steps, a.window)["time_s"])
                times["pymunk"].append(peer_measure(npz, chosen["pymunk"], a.steps, a.window)["time_s"])
            out = {
                "shape": shape,
                "steps": a.steps,
                "window": a.window,
                "balance_within": a.balance,
                "ratio_within": a.ratio,
                "reference_stress_ratio": ref_ratio,
                "gkin_tolerance": chosen.get("gkin"),
                "pymunk_iterations": chosen.get("pymunk"),
            }
            if len(chosen) == 2:
                g, p = min(times["gkin"]), min(times["pymunk"])
                out.update(
                    gkin_s=round(g, 3),
                    gkin_spread=[round(min(times["gkin"]), 3), round(max(times["gkin"]), 3)],
                    pymunk_s=round(p, 3),
                    pymunk_spread=[round(min(times["pymunk"]), 3), round(max(times["pymunk"]), 3)],
                    speedup=round(p / g, 2),
                )
            else:
                out["note"] = "no time-to-answer ratio: " + ", ".join(
                    f"{k} never met the answer" for k in ("gkin", "pymunk") if k not in chosen
                )
            print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
