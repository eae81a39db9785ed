"""Analysis entries in the store: plain zarr I/O of ``runs/<id>/analysis/<path>``.

An entry is a group of arrays (with their dimension names; 0-d results in the ``scalars``
attribute: xarray needs named dimensions on every array) and attributes: ``signature`` (the
items and parameters that made it), ``increments`` (frame pairs), ``status`` (running → complete
or failed, with ``error``) and, written last with the complete mark, ``arrays`` (every array it
holds and its shape). What computes an entry is :mod:`gkin.analysis.evaluate`; this module only
writes and reads it.
"""

from __future__ import annotations

import json

import numpy as np

from gkin.store.arrays import COMPRESSORS


def begin_entry(root, path: str, want: dict):
    """A fresh group for entry ``path`` (any old one removed), marked running with ``want``
    (its signature and increments)."""
    if path in root:
        del root[path]
    g = root.require_group(path)
    g.attrs.update({**want, "status": "running"})
    return g


def write_arrays(group, result: dict) -> None:
    """``{name: (dimension names, array)}`` into ``group`` (module docstring)."""
    scalars = {}
    for name, (dims, arr) in result.items():
        arr = np.asarray(arr)
        if arr.ndim == 0:
            scalars[name] = arr.item()
            continue
        a = group.create_array(name, shape=arr.shape, dtype=arr.dtype, dimension_names=tuple(dims), overwrite=True,
                               compressors=COMPRESSORS)
        a[...] = arr
    if scalars:
        group.attrs["scalars"] = json.loads(json.dumps(scalars, default=float))


def complete_entry(group, result: dict) -> None:
    """Write the arrays, then the mark, with what the entry holds (checked before it is ever
    skipped: :func:`is_current`)."""
    write_arrays(group, result)
    group.attrs.update({"arrays": {name: list(np.shape(arr)) for name, (_, arr) in result.items()
                                   if np.ndim(arr) > 0}, "status": "complete"})


def fail_entry(group, error: str) -> None:
    group.attrs.update({"status": "failed", "error": error})


def is_current(root, path: str, want: dict) -> bool:
    """Whether the stored entry ``path`` is complete with the wanted signature and increments and
    still holds every array its completion recorded, with its shape (an entry that lost an
    array — an interrupted or concurrent writer, a deleted file — is recomputed)."""
    if path not in root:
        return False
    g = root[path]
    attrs = g.attrs
    if attrs.get("status") != "complete" or attrs.get("signature") != want["signature"] \
            or attrs.get("increments") != want["increments"] or not isinstance(attrs.get("arrays"), dict):
        return False
    try:
        for name, shape in attrs["arrays"].items():
            if name not in g or list(g[name].shape) != list(shape):
                return False
    except Exception:  # unreadable metadata: not current
        return False
    return True


def read_entry(run, path: str) -> dict:
    """The arrays and attrs of a stored entry (``distribution/radius(c=2.3)/centres`` …)."""
    g = run.g[f"analysis/{path}"]
    out = {name: a[...] for name, a in g.arrays()}
    attrs = dict(g.attrs)
    out.update(attrs.get("scalars", {}))
    out["attrs"] = attrs
    return out
