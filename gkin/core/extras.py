"""Optional dependencies, each installed by an extra: ``pip install 'gkin[NAME]'``.

A plain install steps grains, stores runs, analyses and reports them. What only some people need
is an extra (``EXTRAS``): files for OVITO and ParaView (``export``), batch clusters (``hpc``),
object stores (``s3``), xarray views (``xarray``). Code that needs one asks :func:`need`, which
fails with one line naming the extra."""

from __future__ import annotations

import importlib
from types import ModuleType

from gkin.errors import SurroundingsError

EXTRAS = {"export": ("ase", "meshio"), "hpc": ("dask_jobqueue",), "s3": ("s3fs",), "xarray": ("xarray",)}


class MissingExtra(SurroundingsError, ImportError):
    """An optional package is not installed; the message names the extra that installs it."""


def need(module: str, extra: str, what: str) -> ModuleType:
    """``module`` imported, or :class:`MissingExtra`: "``what`` needs PACKAGE: pip install 'gkin[extra]'"."""
    if extra not in EXTRAS:
        raise ValueError(f"extra = {extra!r}: must be one of {', '.join(EXTRAS)}")
    try:
        return importlib.import_module(module)
    except ImportError as e:
        top = module.split(".")[0]
        if e.name is not None and e.name.split(".")[0] != top:  # the package is there, something it imports is not
            raise
        raise MissingExtra(f"{what} needs {top}, which is not installed: pip install 'gkin[{extra}]'") from None
