"""Sweep overhead: N small runs on 2 local workers versus the same runs one by one.

Prints one JSON object per line: the single-run wall time (mean of the runs done by hand in one
process, kernels already compiled: ``runs.execute`` then ``evaluate_run``, the work of one sweep
task), the sweep's wall time, the cluster start-up time, and the
ratio  sweep_time / (single × N / workers + start-up)  that the issue bounds at 1.1.

    python benchmarks/sweep.py              # N = 6 runs of 300 disks, 2 workers
    python benchmarks/sweep.py --n 8 --grains 400
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

TEXT = """
[sweep]
name = "bench"
seeds = {seeds}

[simulation.sample]
n_grains = {grains}
[simulation.compression]
velocity = 0.05
axial_strain = 0.02
frame_every = 0.005
"""

BY_HAND = r"""
import json, sys, time
from gkin.study import workflow, execute
from gkin.analysis.evaluate import evaluate_run
from gkin.engines.shared import backend
backend.init("cpu", 1, "f64")
wf = workflow.load(sys.argv[1])
store = sys.argv[2]
# warm-up: compile the kernels once (a sweep worker compiles once too)
warm = workflow.load(sys.argv[3])
execute.run(warm.runs[0].cfg, store + ".warm")
evaluate_run(store + ".warm", warm.runs[0].run_id)
times = []
for spec in wf.runs:  # what the sweep does for each run: the run, then its analyses
    t = time.perf_counter()
    execute.run(spec.cfg, store)
    evaluate_run(store, spec.run_id)
    times.append(time.perf_counter() - t)
print("TIMES", json.dumps(times))
"""


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=6)
    ap.add_argument("--grains", type=int, default=300)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        wfp = os.path.join(d, "bench.toml")
        with open(wfp, "w") as f:
            f.write(TEXT.format(seeds=list(range(1, a.n + 1)), grains=a.grains))
        warm = os.path.join(d, "warm.toml")
        with open(warm, "w") as f:
            f.write(TEXT.format(seeds=[999], grains=a.grains))
        out = subprocess.run(
            [sys.executable, "-c", BY_HAND, wfp, os.path.join(d, "hand.zarr"), warm], capture_output=True, text=True
        )
        line = [l for l in out.stdout.splitlines() if l.startswith("TIMES")]
        if not line:
            print(json.dumps({"error": out.stderr.strip().splitlines()[-3:]}))
            return
        times = json.loads(line[0].split(" ", 1)[1])
        single = sum(times) / len(times)

        from gkin.study import workflow
        from gkin.study.sweep import run_sweep

        wf = workflow.load(wfp)
        t = time.perf_counter()
        res = run_sweep(wf, os.path.join(d, "sweep.zarr"), workers=a.workers, progress=False)
        wall = time.perf_counter() - t
        ideal = single * a.n / a.workers
        print(
            json.dumps(
                {
                    "benchmark": "sweep",
                    "runs": a.n,
                    "grains": a.grains,
                    "workers": a.workers,
                    "single_run_s": round(single, 2),
                    "single_runs_s": [round(x, 2) for x in times],
                    "sweep_wall_s": round(wall, 2),
                    "cluster_startup_s": round(res.startup_s, 2),
                    "ideal_s": round(ideal, 2),
                    "ratio_to_bound": round((wall - res.startup_s) / ideal, 3),
                    "bound": 1.1,
                    "failed": len(res.failed),
                    "note": "each worker compiles the Taichi kernels once on its first run (or loads them from "
                    "the offline cache); that cost is inside sweep_wall_s",
                }
            )
        )


if __name__ == "__main__":
    main()
