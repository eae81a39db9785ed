"""Is the loading quasi-static? The same Tab. II sample loaded at its configured speed and 4×
slower: the peak friction angle and the mean |rotation| at the last frame should not move
(the issue's bounds: < 1° and < 10 %). One JSON object per line.

Both runs share the preparation (same configuration and seed, only ``compression.velocity``
differs), so they start from the same frame 0 bit for bit; each is a complete run in
``--store`` (resumed if already there: the configured-speed run is the main job's when
``--store out/rotation.zarr``). Printed: per run its velocity, inertial number (stored with the
run), peak friction angle asin(max (σ1 − σ3)/(σ1 + σ3)), mean mobilised angle over ε_a ≥ 5 %,
mean |rotation| at the last frame (since frame 0), true-area volumetric strain at the end, wall
time; then the differences and whether they are within the bounds.

    python benchmarks/quasistatic.py --shape disks --store out/rotation.zarr     # ~35 min
    python benchmarks/quasistatic.py --shape disks --n-grains 600 --axial-strain 0.1

A single sample's peak is one draw: two runs that differ in anything diverge grain by grain
(chaos), so part of any difference is sample noise, larger for fewer grains.

Measured here (2000 grains, to 20 %, I ≈ 8e-5 → 2e-5):
- elongated polygons: peak 27.13° → 26.58° (−0.55°), mean |rotation| 15.9° → 16.2° (+1.7 %): within
  both bounds;
- disks: peak 21.16° → 21.74° (+0.58°) but mean |rotation| 55.5° → 85.9° (+55 %), median 32.9° →
  42.1°: **not** within 10 %. The rigid disks' rotations grow with time, not only with strain:
  rolling without sliding dissipates nothing in contact dynamics (restitution 0 acts on normal
  velocities only), 2.4 % of the grains turn more than 360° in the slow run (0.8 % in the fast),
  up to 16 turns, and the rattlers' mean goes 90° → 125°. A tighter solver (tolerance 3e-5
  instead of 1.666e-4) lowers the fast run's mean at 10 % by 10 % only (34.5° → 31.5°), so it is
  not the solver's noise. Polygons were not measured (about 30 min).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def measures(run) -> dict:
    s = -run.series("stress")
    q = (s[:, 1, 1] - s[:, 0, 0]) / (s[:, 1, 1] + s[:, 0, 0])
    ea = run.series("axial_strain")
    rot = run.series("rotation")
    w = run.series("walls")
    area = (w[:, 1] - w[:, 0]) * (w[:, 3] - w[:, 2])
    return {"velocity": run.params["compression"]["velocity"], "inertial_number": run.attrs["loading"]["inertial_number"],
            "peak_friction_angle_deg": math.degrees(math.asin(float(q.max()))),
            "mobilised_angle_after_5pct_deg": math.degrees(math.asin(float(q[ea >= 0.05].mean()))) if (ea >= 0.05).any() else None,
            "mean_abs_rotation_deg": float(np.degrees(np.abs(rot[-1] - rot[0]).mean())),
            "axial_strain": float(ea[-1]), "volumetric_strain": float(np.log(area[-1] / area[0])),
            "wall_s": run.attrs["timings"]["wall_s"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shape", default="disks", choices=("disks", "polygons", "elongated"))
    ap.add_argument("--store", default=str(ROOT / "out" / "quasistatic.zarr"))
    ap.add_argument("--slowdown", type=float, default=4.0)
    ap.add_argument("--n-grains", type=int, default=None, help="fewer grains than Tab. II's 2000")
    ap.add_argument("--axial-strain", type=float, default=None, help="stop earlier than 20 %%")
    args = ap.parse_args(argv)

    from gkin import config, runs
    from gkin.engines import backend
    from gkin.store import open_store

    backend.init("cpu", 1, "f64")
    base = config.to_dict(config.load(ROOT / "configs" / f"cd_tab2_{args.shape}.toml"))
    if args.n_grains:
        base["sample"]["n_grains"] = args.n_grains
    if args.axial_strain:
        base["compression"]["axial_strain"] = args.axial_strain
    out = []
    for factor in (1.0, args.slowdown):
        d = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
        d["compression"] = {**base["compression"], "velocity": base["compression"]["velocity"] / factor}
        cfg = config.from_dict(d)
        t = time.perf_counter()
        res = runs.execute(cfg, args.store)
        m = {"shape": args.shape, "n": cfg.sample.n_grains, "slowdown": factor, "run": res.run_id,
             "computed_now": res.status == "complete", **measures(open_store(args.store, mode="r").run(res.run_id))}
        m["this_call_s"] = time.perf_counter() - t
        print(json.dumps(m), flush=True)
        out.append(m)
    a, b = out
    dphi = b["peak_friction_angle_deg"] - a["peak_friction_angle_deg"]
    drot = b["mean_abs_rotation_deg"] / a["mean_abs_rotation_deg"] - 1
    print(json.dumps({"peak_angle_change_deg": dphi, "mean_rotation_change": drot,
                      "mobilised_angle_change_deg": (b["mobilised_angle_after_5pct_deg"] or 0) - (a["mobilised_angle_after_5pct_deg"] or 0),
                      "within_1_deg": abs(dphi) < 1.0, "within_10_pct": abs(drot) < 0.10}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
