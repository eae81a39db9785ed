"""Simulation engines (Taichi kernels). Nothing here imports analysis, the store, the sweep or dask.

The biaxial protocol (:mod:`gkin.engines.shared.biaxial`) drives an engine through the
:class:`gkin.engines.shared.engine.Engine` interface only, and picks its class by the configuration's
``engine`` key here.
"""

ENGINES = {"dem": ("gkin.engines.dem", "DEM"), "cd": ("gkin.engines.cd", "ContactDynamics")}


def engine_class(name: str):
    """The engine class of ``engine = name`` (``ENGINES``)."""
    import importlib

    try:
        module, cls = ENGINES[name]
    except KeyError:
        raise ValueError(f"engine {name!r}: must be one of {', '.join(ENGINES)}") from None
    return getattr(importlib.import_module(module), cls)
