"""All built-in analysis combinations on one increment of a 2500-grain run (one JSON line).

Makes (once, cached under ~/.cache/gkin-bench) a Tab. I-sized DEM run to 1 % axial strain with
frames every 0.5 %, then times, on the increment (0, 1): every neighbour definition, every
compatible local variable, every estimator and the orientation distributions — the work
``gkin analyze`` does per increment — excluding zarr writes; and separately one full
``evaluate_run`` (with writes) per increment.

    python benchmarks/analysis.py
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time


def main() -> None:
    import argparse

    argparse.ArgumentParser(
        description="All built-in analysis combinations on one increment of a 2500-grain "
        "run (one JSON line); the run is made once and cached under ~/.cache/gkin-bench."
    ).parse_args()
    from gkin.analysis import plugins as plugins_mod
    from gkin.analysis.evaluate import _Context, entries_for, evaluate_run, increments_of
    from gkin.core import config
    from gkin.engines.shared import backend
    from gkin.store import open_store
    from gkin.study import execute

    cache = os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "gkin-bench", "analysis.zarr"
    )
    cfg = config.from_dict({"sample": {"n_grains": 2500}, "compression": {"axial_strain": 0.01, "frame_every": 0.005}})
    if not os.path.exists(cache):
        backend.init("cpu", 1, "f64")
        execute.run(cfg, cache)
    run = open_store(cache, mode="r").run(cfg.run_id())
    regs = plugins_mod.registered(plugins_mod.manager())
    incs = increments_of(run)
    entries = entries_for(regs)
    ctx = _Context(run, incs, 36)
    t = time.perf_counter()
    ctx.load(0)
    t_load = time.perf_counter() - t
    t = time.perf_counter()
    for e in entries:
        e.per_increment(ctx)
    t_all = time.perf_counter() - t
    with tempfile.TemporaryDirectory() as d:
        tmp = os.path.join(d, "s.zarr")
        shutil.copytree(cache, tmp)
        g = open_store(tmp).run(run.id).g
        if "analysis" in g:
            del g["analysis"]
        t = time.perf_counter()
        rows = evaluate_run(tmp, run.id)
        t_eval = time.perf_counter() - t
    print(
        json.dumps(
            {
                "benchmark": "analysis",
                "n": run.n_grains,
                "entries": len(entries),
                "increments": len(incs),
                "load_increment_s": round(t_load, 3),
                "all_combinations_one_increment_s": round(t_all, 3),
                "bound_s": 1.0,
                "evaluate_run_with_writes_s": round(t_eval, 2),
                "evaluated_entries": len(rows),
            }
        )
    )


if __name__ == "__main__":
    main()
