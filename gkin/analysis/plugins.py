"""The plugin manager: hook specs, built-in plugins, entry points of group "gkin", named modules.

As in tox 4: add the specs → register the built-ins → load entry points → ``check_pending()``
(a misspelt hook fails at start-up, not silently).
"""

from __future__ import annotations

import importlib
import os
from dataclasses import dataclass

import pluggy

from gkin.analysis import hookspecs

hookimpl = pluggy.HookimplMarker("gkin")

BUILTIN_MODULES: tuple[str, ...] = ()


class PluginError(ValueError):
    pass


@dataclass(frozen=True)
class Registered:
    kind: str  # run_analysis | …
    name: str
    plugin: str
    version: str
    item: object


def manager(modules=(), *, entry_points: bool = True) -> pluggy.PluginManager:
    pm = pluggy.PluginManager("gkin")
    pm.add_hookspecs(hookspecs)
    for name in BUILTIN_MODULES:
        pm.register(importlib.import_module(name), name=name)
    if entry_points:
        pm.load_setuptools_entrypoints("gkin")
    for name in modules:
        try:
            mod = importlib.import_module(name)
        except ImportError as e:
            raise PluginError(f"plugin module = {name!r}: cannot be imported ({e})") from None
        if pm.is_registered(mod) or pm.has_plugin(name):
            continue
        pm.register(mod, name=name)
    pm.check_pending()
    if os.environ.get("GKIN_TRACE_PLUGINS"):
        pm.trace.root.setwriter(print)
        pm.enable_tracing()
    return pm


def _plugin_of(pm, impl) -> tuple[str, str]:
    name = pm.get_name(impl.plugin) or repr(impl.plugin)
    dist = dict(pm.list_plugin_distinfo())
    info = dist.get(impl.plugin)
    version = getattr(info, "version", None) or getattr(impl.plugin, "__version__", None)
    if version is None:
        import gkin

        version = gkin.__version__
    return name, str(version)


def registered(pm) -> list[Registered]:
    out = []
    seen = set()
    for hook, kind in (("gkin_run_analyses", "run_analysis"),):
        for impl in getattr(pm.hook, hook).get_hookimpls():
            pname, pver = _plugin_of(pm, impl)
            for item in impl.function() or []:
                key = (kind, item.name)
                if key in seen:
                    raise PluginError(f"{kind} = {item.name!r}: registered twice (again by plugin {pname})")
                seen.add(key)
                out.append(Registered(kind, item.name, pname, pver, item))
    return out
