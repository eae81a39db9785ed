"""Is a statistic the material's or the loading rate's? Runs ``workflows/quasistatic.toml`` (the
Tab. II disk and polygon tests on 500 grains to 10 %, at the configured speed, 4× and 16× slower,
two seeds; complete runs are kept) into ``--store``, then prints one JSON object per line: per
material and rate, the peak friction angle and the inertial number; per rotation statistic (mean,
median, 5 % trimmed mean of |θ| of every grain, the never-rattlers and the grains away from the
walls; the rattlers' share of Σ|θ|) its value at each rate (mean over the seeds, and each seed's),
its change between consecutive rates and whether it is converged: within 10 % between the two
slowest (:mod:`gkin.analysis.rate`, what the report states).

    python benchmarks/quasistatic.py --store out/rotation.zarr     # ~10 min on 2 cores

Measured here (2026-12-21, 2 cores; values at 10 %, 1× / 4× / 16× slower, mean of two seeds):
- disks: mean |θ| of every grain 35.4° / 37.6° / 65.5° (+74 % from 4× to 16×), median 22.4° /
  23.6° / 27.3° (+16 %); of the never-rattlers: median 20.4° / 20.2° / 19.2° (−5 %), trimmed mean
  25.8° / 24.7° / 23.4° (−5 %): converged; the rattlers' share of Σ|θ| 0.41 / 0.56 / 0.73;
- polygons: mean of every grain 11.0° / 11.2° / 14.8° (+33 %); median 7.0° / 7.2° / 7.3° (+1 %);
  never-rattlers' mean, median, trimmed mean converged (+4 %, +2 %, +1 %).
A grain without contacts keeps its spin (rigid contacts dissipate nothing in rolling), so the
longer a test lasts, the more its rattlers turn: statistics they weigh follow time, not strain.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def peak_friction_angle(run) -> float:
    s = -run.series("stress")
    q = (s[:, 1, 1] - s[:, 0, 0]) / (s[:, 1, 1] + s[:, 0, 0])
    return math.degrees(math.asin(float(q.max())))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", default=str(ROOT / "out" / "quasistatic.zarr"))
    ap.add_argument("--workflow", default=str(ROOT / "workflows" / "quasistatic.toml"))
    ap.add_argument("--no-run", action="store_true", help="only read what the store holds")
    args = ap.parse_args(argv)
    if not args.no_run:
        subprocess.run(
            [sys.executable, "-m", "gkin.cli", "sweep", args.workflow, "--store", args.store],
            check=True,
            stdout=subprocess.DEVNULL,
        )

    import gkin
    from gkin.analysis import rate
    from gkin.outputs.report import material_of

    runs = list(gkin.open(args.store, mode="r").runs())
    for fam in rate.families(runs):
        mat = f"{material_of(fam['params'])}, {fam['params']['sample']['n_grains']} grains"
        for v in fam["velocities"]:
            rs = fam["runs"][v]
            print(
                json.dumps(
                    {
                        "material": mat,
                        "velocity": v,
                        "slowdown": fam["velocities"][0] / v,
                        "inertial_number": float(np.mean([r.attrs["loading"]["inertial_number"] for r in rs])),
                        "peak_friction_angle_deg": [round(peak_friction_angle(r), 2) for r in rs],
                        "wall_s": [round(r.attrs.get("timings", {}).get("wall_s", float("nan")), 1) for r in rs],
                    }
                ),
                flush=True,
            )
        for row in rate.compare(fam):
            print(
                json.dumps(
                    {
                        "material": mat,
                        "statistic": row["statistic"],
                        "population": row["population"],
                        "axial_strain": row["axial_strain"],
                        "slowdown": row["slowdown"],
                        "mean": [round(x, 3) for x in row["mean"]],
                        "per_seed": [[round(x, 3) for x in p] for p in row["per_seed"]],
                        "change": [round(c, 3) for c in row["change"]],
                        "converged": row["converged"],
                    }
                ),
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
