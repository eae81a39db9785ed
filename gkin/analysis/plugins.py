"""The plugin manager: hook specs, built-in plugins, entry points of group "gkin", named modules.

As in tox 4: add the specs → register the built-ins (through the same hooks as anyone) → load
the entry points → register named modules → ``check_pending()`` (a misspelt hook fails at
start-up, not silently). Items are collected by calling the hooks through pluggy (``pm.hook``),
one plugin at a time so that each item is attributed to the plugin that registered it.

Environment: ``GKIN_TRACE_PLUGINS=1`` writes every hook call and what it returned to stderr
(a monitor installed with ``add_hookcall_monitoring``); ``GKIN_ENTRY_POINTS=0`` loads no
installed plugin packages (the built-ins and named modules only: what gkin's own tests use).
"""

from __future__ import annotations

import importlib
import os
from dataclasses import dataclass

import pluggy

from gkin.analysis import hookspecs
from gkin.errors import InputError
from gkin.version import __version__

hookimpl = pluggy.HookimplMarker("gkin")

BUILTIN_MODULES = (
    "gkin.analysis.neighbours",
    "gkin.analysis.variables",
    "gkin.analysis.estimators",
    "gkin.analysis.statistics",
    "gkin.analysis.state",
    "gkin.analysis.convergence",
)
HOOKS = (
    ("gkin_neighbour_definitions", "neighbours"),
    ("gkin_local_variables", "variable"),
    ("gkin_strain_estimators", "estimator"),
    ("gkin_run_analyses", "run_analysis"),
)


class PluginError(InputError):
    pass


def _item_types():
    from gkin.analysis import items

    return {
        "neighbours": items.NeighbourDefinition,
        "variable": items.LocalVariable,
        "estimator": items.StrainEstimator,
        "run_analysis": items.RunAnalysis,
    }


@dataclass(frozen=True)
class Registered:
    kind: str  # neighbours | variable | estimator | run_analysis
    label: str  # name with parameters, unique per kind
    plugin: str
    version: str  # the plugin's version
    item: object

    @property
    def signature(self) -> dict:
        import json

        return {
            "plugin": self.plugin,
            "plugin_version": self.version,
            "version": str(getattr(self.item, "version", "1")),
            "params": json.loads(json.dumps(getattr(self.item, "params", {}), default=str)),
        }


def _entry_points_wanted(entry_points: bool | None) -> bool:
    if entry_points is not None:
        return entry_points
    return os.environ.get("GKIN_ENTRY_POINTS", "1").strip().lower() not in ("0", "false", "no", "off")


def _install_tracer(pm: pluggy.PluginManager, write=None) -> None:
    """Write each hook call (its implementations) and its outcome (items returned, or the error)."""
    import sys

    write = write or (lambda line: print(line, file=sys.stderr, flush=True))

    def before(hook_name, hook_impls, kwargs):
        names = ", ".join(pm.get_name(i.plugin) or repr(i.plugin) for i in hook_impls)
        args = ", ".join(f"{k}={v!r}" for k, v in kwargs.items())
        write(f"gkin plugins: {hook_name}({args}) -> [{names}]")

    def after(outcome, hook_name, hook_impls, kwargs):
        if outcome.exception is not None:
            write(f"gkin plugins: {hook_name} raised {type(outcome.exception).__name__}: {outcome.exception}")
            return
        res = outcome.get_result()
        labels = [getattr(it, "label", repr(it)) for part in res for it in (part or [])]
        write(f"gkin plugins: {hook_name} returned {len(labels)} items: {', '.join(labels)}")

    pm.add_hookcall_monitoring(before, after)


def manager(modules=(), *, entry_points: bool | None = None) -> pluggy.PluginManager:
    """The plugin manager: built-ins, installed packages (``entry_points``; default: unless
    ``GKIN_ENTRY_POINTS=0``), then the named ``modules``."""
    pm = pluggy.PluginManager("gkin")
    pm.add_hookspecs(hookspecs)
    for name in BUILTIN_MODULES:
        pm.register(importlib.import_module(name), name=name)
    if _entry_points_wanted(entry_points):
        try:
            pm.load_setuptools_entrypoints("gkin")
        except Exception as e:  # an installed plugin that fails to import or to register
            raise PluginError(
                f"entry points of group 'gkin': a plugin failed to load "
                f"({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})"
            ) from None
    for name in modules:
        try:
            mod = importlib.import_module(name)
        except ImportError as e:
            raise PluginError(f"plugin = {name!r}: cannot be imported ({e})") from None
        except Exception as e:  # the module raised while importing
            raise PluginError(f"plugin = {name!r}: raised on import ({type(e).__name__}: {e})") from None
        if not pm.is_registered(mod):
            try:
                pm.register(mod, name=name)
            except pluggy.PluginValidationError as e:
                raise PluginError(f"plugin = {name!r}: {e}") from None
    try:
        pm.check_pending()
    except pluggy.PluginValidationError as e:  # a misspelt hook
        raise PluginError(f"plugins: {e}") from None
    if os.environ.get("GKIN_TRACE_PLUGINS", "").strip() not in ("", "0"):
        _install_tracer(pm)
    return pm


def _plugin_of(pm, plugin) -> tuple[str, str]:
    name = pm.get_name(plugin) or repr(plugin)
    for p, dist in pm.list_plugin_distinfo():
        if p is plugin:  # an installed package: named by its distribution
            return str(dist.project_name), str(dist.version)
    version = getattr(plugin, "__version__", None)
    if version is None:
        version = __version__
    return name, str(version)


def _call_one(pm: pluggy.PluginManager, hook: str, plugin, pname: str) -> list:
    """The hook ``hook`` of one plugin, called through pluggy (``subset_hook_caller``: tracing and
    monitoring see it); a plugin's error names the plugin."""
    others = [p for p in pm.get_plugins() if p is not plugin]
    try:
        results = pm.subset_hook_caller(hook, remove_plugins=others)(gkin_version=__version__)
    except PluginError:
        raise
    except (Exception, SystemExit) as e:
        raise PluginError(f"{hook} of {pname}: raised {type(e).__name__}: {e}") from None
    return results


def registered(pm) -> list[Registered]:
    """Every registered item, with the plugin (and its version) that registered it."""
    out = []
    seen: dict[tuple, str] = {}
    ITEM_TYPES = _item_types()
    for hook, kind in HOOKS:
        for impl in reversed(getattr(pm.hook, hook).get_hookimpls()):  # registration order
            pname, pver = _plugin_of(pm, impl.plugin)
            for items in _call_one(pm, hook, impl.plugin, pname):
                if items is None:
                    items = []
                if not isinstance(items, (list, tuple)):
                    raise PluginError(
                        f"{hook} of {pname}: returned {type(items).__name__}, must return a list of "
                        f"{ITEM_TYPES[kind].__name__}"
                    )
                for item in items:
                    if not isinstance(item, ITEM_TYPES[kind]):
                        raise PluginError(f"{hook} of {pname}: returned {item!r}, not a {ITEM_TYPES[kind].__name__}")
                    key = (kind, item.label)
                    if key in seen:
                        raise PluginError(f"{kind} = {item.label!r}: registered by {seen[key]} and again by {pname}")
                    seen[key] = pname
                    out.append(Registered(kind, item.label, pname, pver, item))
    return out
