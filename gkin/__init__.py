"""gkin — change of scale of kinematic variables in granular materials.

Data flows one way: config → engines → store → analysis → figures.

``gkin.open(store)`` opens a store (→ ``gkin.store.Store``). It is imported on first use, so
that the engines' layer (``gkin.engines``, ``gkin.core.config``) imports without zarr: a machine that
only steps grains (a GPU benchmark, benchmarks/gpu/) needs taichi, numpy and scipy alone.
"""

from gkin.version import __version__  # noqa: F401


def __getattr__(name: str):
    if name == "open":
        from gkin.store import open_store

        return open_store
    raise AttributeError(f"module 'gkin' has no attribute {name!r}")
