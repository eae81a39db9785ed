"""Evaluate every selected analysis on a stored run, storing results next to the trajectory.

Results go under ``runs/<id>/analysis/<name>/`` with attrs ``plugin``, ``plugin_version``,
``version`` and ``params``; what is stored with the same version and parameters is skipped. A
plugin that raises fails its own entry (``status = failed`` with the traceback), never the
store or the other analyses.
"""

from __future__ import annotations

import json
import traceback

import numpy as np

from gkin.analysis import plugins as plugins_mod
from gkin.store import open_store


def _signature(reg) -> dict:
    item = reg.item
    return {"plugin": reg.plugin, "plugin_version": reg.version, "version": str(item.version),
            "params": json.loads(json.dumps(getattr(item, "params", {}), default=str))}


def evaluate_run(store_path: str, run_id: str, *, plugins=None, modules=(), strain_window=None,
                 pm=None) -> list[dict]:
    """Evaluate on one complete run; returns one row per analysis: name, status, (error)."""
    pm = pm or plugins_mod.manager(modules)
    regs = plugins_mod.registered(pm)
    if plugins:
        names = {r.name for r in regs}
        for p in plugins:
            if p not in names:
                raise plugins_mod.PluginError(f"plugins = {p!r} in [analysis]: no such analysis "
                                              f"(registered: {', '.join(sorted(names)) or 'none'})")
        regs = [r for r in regs if r.name in plugins]
    store = open_store(store_path)
    run = store.run(run_id)
    if not run.complete:
        return [{"name": r.name, "status": "skipped", "error": f"run is {run.status}"} for r in regs]
    rows = []
    ag = run.g.require_group("analysis")
    for reg in regs:
        sig = _signature(reg)
        if reg.name in ag and ag[reg.name].attrs.get("status") == "complete" and \
                all(ag[reg.name].attrs.get(k) == v for k, v in sig.items()):
            rows.append({"name": reg.name, "status": "skipped"})
            continue
        if reg.name in ag:
            del ag[reg.name]
        g = ag.create_group(reg.name)
        g.attrs.update({**sig, "status": "running"})
        try:
            result = reg.item.compute(run)
            for aname, (dims, arr) in result.items():
                arr = np.asarray(arr)
                a = g.create_array(aname, shape=arr.shape, dtype=arr.dtype, dimension_names=tuple(dims))
                a[...] = arr
            g.attrs.update({"status": "complete"})
            rows.append({"name": reg.name, "status": "complete"})
        except Exception:
            g.attrs.update({"status": "failed", "error": traceback.format_exc()})
            rows.append({"name": reg.name, "status": "failed", "error": traceback.format_exc().splitlines()[-1]})
    return rows
