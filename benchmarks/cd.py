"""Contact-dynamics throughput on the Tab. II samples, one JSON object per line.

For each material of Tab. II (2000 rigid disks, polygons, elongated polygons; ``configs/
cd_tab2_*.toml``) the consolidated sample is taken from frame 0 of that run in ``--store`` (the
store ``gkin sweep workflows/rotation.toml`` writes), or generated and consolidated here when
the store does not hold it; then ``--steps`` steps of the biaxial compression are timed (kernels
compiled before the clock starts). Printed per material::

    {"engine": "cd", "shape": "polygon", "n": 2000, "contacts": 4100, "candidates": 5200,
     "contact_iterations_per_s": 3e7, "iterations_per_step": 300, "steps_per_s": 20}

``contacts`` carry force, ``candidates`` are every contact the solver sweeps (gap below the alert
distance); contact iterations = candidates × sweeps. Then, for each Tab. II run the store holds
complete, its wall time to 20 % axial strain (``{"tab2_run": …, "wall_s": …}``) and their sum.

    python benchmarks/cd.py --store out/rotation.zarr
    python benchmarks/cd.py --steps 200 --shapes disks

What limits it: the Gauss–Seidel sweeps, sequential by nature and bound by memory latency (the
two bodies of a contact are random accesses); measured here ≈ 2.5e7 contact iterations/s on one
thread for disks and polygons. Elongated polygons converge in ~25 sweeps, and the separating-
axis detection (5–8 × 5–8 vertices per pair, every step) then costs as much as the sweeps.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHAPES = ("disks", "polygons", "elongated")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", default=str(ROOT / "out" / "rotation.zarr"))
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--shapes", nargs="*", default=list(SHAPES), choices=SHAPES)
    args = ap.parse_args(argv)

    from gkin import config
    from gkin.engines import backend
    from gkin.engines.biaxial import BiaxialTest
    from gkin.store import open_store

    backend.init("cpu", 1, "f64")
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
            info.update(sample="prepared here", consolidate_s=round(time.perf_counter() - t0, 1),
                        consolidation_steps=test.prepared["steps"])
        test.sys.advance(5)  # compile, warm start
        t0 = time.perf_counter()
        d = test.sys.advance(args.steps)
        el = time.perf_counter() - t0
        ips = d["mean_iterations"]
        print(json.dumps({
            "engine": "cd", "shape": cfg.sample.shape, "n": cfg.sample.n_grains,
            "contacts": d["n_contacts"], "candidates": d["candidates"],
            "contact_iterations_per_s": float(f"{ips * d['candidates'] * args.steps / el:.3g}"),
            "iterations_per_step": round(ips, 1), "steps_per_s": round(args.steps / el, 2),
            "unconverged_steps": d["unconverged_steps"], **info,
        }), flush=True)
        test.release()
        if run is not None and run.complete:
            t = run.attrs.get("timings", {})
            walls.append(t.get("wall_s", float("nan")))
            print(json.dumps({"tab2_run": shape, "run_id": rid, "wall_s": round(t.get("wall_s", float("nan")), 1),
                              "consolidate_s": round(t.get("consolidate_s", float("nan")), 1),
                              "compress_s": round(t.get("compress_s", float("nan")), 1),
                              "steps": t.get("steps"), "worker": run.attrs.get("worker")}), flush=True)
    if len(walls) == len(SHAPES):
        print(json.dumps({"tab2_runs_total_wall_s": round(sum(walls), 1),
                          "note": "sum of the three runs' own wall times; a sweep on 2 workers overlaps them"}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
