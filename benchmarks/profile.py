"""Where the main job's time goes: per run and per phase, from a store ``gkin sweep`` made.

Phases (seconds of one worker): generation of the gas; compaction (isotropic, frictionless, to
σ₀); equilibrium at rest (friction restored, cycled until static and at rest); compression (the
steps of the test or branch, frames excluded); frames (taking a frame off the engine and writing
it to the store); analyses (every entry's own computation, from its ``wall_s``) and the reading
of the increments' frames they share. Then the report, timed here (``gkin.outputs.report.build`` into a
temporary folder). The sum of the runs' phases is CPU time on the workers; the sweep's wall time
is about that over the workers when they are kept busy.

    gkin sweep workflows/rotation.toml --store out/rotation.zarr
    python benchmarks/profile.py out/rotation.zarr [--no-report] [--json]

A run made before the phases were recorded (before 2026-12-22: no ``frames_s``, no entry ``wall_s``)
prints NaN for what it lacks.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from collections import defaultdict

import numpy as np

PHASES = ("generate", "compaction", "equilibrium", "compression", "frames", "analyses", "frames read")


def _entry_seconds(run) -> tuple[float, float, int]:
    """(Σ entries' wall_s, the last evaluation's frame reading, entries without a time)."""
    if "analysis" not in run.g:
        return 0.0, 0.0, 0
    root = run.g["analysis"]
    total, missing = 0.0, 0

    def walk(g):
        nonlocal total, missing
        a = g.attrs
        if "status" in a:
            if "wall_s" in a:
                total += float(a["wall_s"])
            else:
                missing += 1
            return
        for _, sub in g.groups():
            walk(sub)

    walk(root)
    return total, float(root.attrs.get("frames_read_s", math.nan)), missing


def material(run) -> str:
    p = run.params
    shape = p.get("sample", {}).get("shape", "disk")
    name = f"{p.get('engine', 'dem').upper()} {shape}"
    b = p.get("branch")
    return f"{name}, {b['condition']} branch" if b else name


def run_phases(run) -> dict:
    t = run.attrs.get("timings", {})
    nan = math.nan
    frames = float(t.get("frames_s", nan))
    compaction = sum(float(t.get(k, 0.0)) for k in ("grow_s", "isotropic_s")) if "isotropic_s" in t else nan
    analyses, read, missing = _entry_seconds(run)
    return {
        "run": run.id,
        "material": material(run),
        "seed": run.params.get("seed"),
        "grains": run.n_grains,
        "steps": int(t.get("steps", 0)),
        "wall_s": float(t.get("wall_s", nan)),
        "generate": float(t.get("generate_s", 0.0))
        if "branch" not in run.params or not run.params.get("branch")
        else 0.0,
        "compaction": compaction if not run.params.get("branch") else 0.0,
        "equilibrium": float(t.get("equilibrium_s", nan)) if not run.params.get("branch") else 0.0,
        "compression": float(t.get("compress_s", nan)) - (frames if math.isfinite(frames) else 0.0),
        "frames": frames,
        "analyses": analyses if not missing else nan,
        "frames read": read,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("store", nargs="?", default="out/rotation.zarr")
    ap.add_argument("--no-report", action="store_true", help="do not time the report")
    ap.add_argument("--json", action="store_true", help="one JSON object per run, then the totals")
    a = ap.parse_args(argv)
    from gkin.store import open_store

    st = open_store(a.store, mode="r")
    rows = [run_phases(r) for r in st.runs() if r.complete]
    report_s = math.nan
    if not a.no_report:
        from gkin.outputs import report

        with tempfile.TemporaryDirectory() as tmp:
            t = time.perf_counter()
            report.build(a.store, tmp, progress=False)
            report_s = time.perf_counter() - t
    by = defaultdict(lambda: defaultdict(float))
    for r in rows:
        for p in PHASES:
            by[r["material"]][p] += r[p]
        by[r["material"]]["runs"] += 1
    total = {p: float(np.sum([r[p] for r in rows])) for p in PHASES}
    cpu = sum(v for v in total.values() if math.isfinite(v))
    if a.json:
        for r in rows:
            print(json.dumps(r))
        print(json.dumps({"total": total, "report_s": report_s, "cpu_s": cpu}))
        return 0
    w = max(len(m) for m in by) if by else 10
    print(f"{'material':<{w}} runs " + " ".join(f"{p:>12}" for p in PHASES) + f" {'sum':>8}")
    for m, v in sorted(by.items()):
        s = sum(v[p] for p in PHASES if math.isfinite(v[p]))
        print(f"{m:<{w}} {int(v['runs']):>4} " + " ".join(f"{v[p]:>12.1f}" for p in PHASES) + f" {s:>8.1f}")
    print(f"{'all runs':<{w}} {len(rows):>4} " + " ".join(f"{total[p]:>12.1f}" for p in PHASES) + f" {cpu:>8.1f}")
    share = {p: total[p] / cpu for p in PHASES if math.isfinite(total[p]) and cpu}
    print("share of the runs' CPU time: " + ", ".join(f"{p} {100 * s:.0f} %" for p, s in share.items()))
    print(f"report: {report_s:.1f} s (one process)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
