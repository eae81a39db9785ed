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
    """``{name: (dimension names, array)}`` into ``group`` (module docstring). Arrays of one
    shape, dtype and dimension names are packed into one array ``packed<i>`` with a leading
    ``quantity`` dimension (the group's ``packed`` attribute lists their names in order): an entry
    is a few files, not one or two per array (object stores and parallel file systems hold
    many small files badly). :func:`read_entry` unpacks them."""
    scalars: dict = {}
    buckets: dict[tuple, list] = {}
    for name, (dims, arr) in result.items():
        arr = np.asarray(arr)
        if arr.ndim == 0:
            scalars[name] = arr.item()
            continue
        buckets.setdefault((tuple(dims), arr.dtype.str, arr.shape), []).append((name, arr))
    packed: dict[str, list[str]] = {}
    for (dims, _, _shape), members in buckets.items():
        if len(members) == 1:
            name, arr = members[0]
            _array(group, name, arr, dims)
            continue
        key = f"packed{len(packed)}"
        _array(group, key, np.stack([a for _, a in members]), ("quantity", *dims))
        packed[key] = [name for name, _ in members]
    if scalars:
        group.attrs["scalars"] = json.loads(json.dumps(scalars, default=float))
    if packed:
        group.attrs["packed"] = packed


def _array(group, name, arr, dims) -> None:
    a = group.create_array(
        name, shape=arr.shape, dtype=arr.dtype, dimension_names=tuple(dims), overwrite=True, compressors=COMPRESSORS
    )
    a[...] = arr


def _stored_shapes(group) -> dict:
    """name → shape of every array an entry holds, packed ones unpacked."""
    packed = dict(group.attrs.get("packed", {}))
    out = {}
    for name, a in group.arrays():
        if name in packed:
            out.update({q: list(a.shape[1:]) for q in packed[name]} if a.shape[0] == len(packed[name]) else {})
        else:
            out[name] = list(a.shape)
    return out


def complete_entry(group, result: dict, wall_s: float | None = None) -> None:
    """Write the arrays, then the mark, with what the entry holds (checked before it is ever
    skipped: :func:`is_current`) and, where given, the seconds its computation took (not read
    back by anything but the profile, ``benchmarks/profile.py``)."""
    from gkin.store.integrity import manifest

    write_arrays(group, result)
    extra = {} if wall_s is None else {"wall_s": float(wall_s)}
    group.attrs.update(
        {
            "arrays": {name: list(np.shape(arr)) for name, (_, arr) in result.items() if np.ndim(arr) > 0},
            "manifest": manifest(group, entry=True),
            "status": "complete",
            **extra,
        }
    )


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
    if (
        attrs.get("status") != "complete"
        or attrs.get("signature") != want["signature"]
        or attrs.get("increments") != want["increments"]
        or not isinstance(attrs.get("arrays"), dict)
    ):
        return False
    try:
        held = _stored_shapes(g)
        for name, shape in attrs["arrays"].items():
            if held.get(name) != list(shape):
                return False
        from gkin.store.integrity import check_entry

        if check_entry(g, digests=False):  # a chunk missing or of another size (or no manifest)
            return False
    except Exception:  # unreadable metadata: not current
        return False
    return True


def list_entries(run) -> list[dict]:
    """Every stored entry of a run: path, status, its arrays' names and shapes (what
    ``gkin show STORE --run ID --entries`` prints)."""
    if "analysis" not in run.g:
        return []
    out = []

    def walk(group, prefix):
        attrs = group.attrs
        if "status" in attrs:
            out.append({"path": prefix, "status": attrs.get("status"), "arrays": _stored_shapes(group)})
            return
        for name, sub in sorted(group.groups()):
            walk(sub, f"{prefix}/{name}" if prefix else name)

    walk(run.g["analysis"], "")
    return out


def entry_dims(run, path: str) -> dict[str, tuple]:
    """The dimension names of every array of a stored entry (packed ones unpacked; 0-d results,
    kept in the ``scalars`` attribute, have ())."""
    g = run.g[f"analysis/{path}"]
    packed = dict(g.attrs.get("packed", {}))
    out = {name: () for name in g.attrs.get("scalars", {})}
    for name, a in g.arrays():
        dims = tuple(a.metadata.dimension_names or ())
        if name in packed:
            out.update({q: dims[1:] for q in packed[name]})
        else:
            out[name] = dims
    return out


def read_entry(run, path: str) -> dict:
    """The arrays and attrs of a stored entry (``distribution/radius(c=2.3)/centres`` …); a path
    that is not stored names the nearest stored ones."""
    if "analysis" not in run.g or path not in run.g["analysis"] or "status" not in run.g["analysis"][path].attrs:
        import difflib

        from gkin.store.arrays import StoreError

        stored = [e["path"] for e in list_entries(run)]
        near = difflib.get_close_matches(path, stored, n=3, cutoff=0.4)
        hint = (
            f"nearest stored: {', '.join(near)}"
            if near
            else (
                f"{len(stored)} entries stored (gkin show STORE --run {run.id} --entries)"
                if stored
                else "no analysis is stored (gkin analyze STORE)"
            )
        )
        raise StoreError(f"entry = {path!r} of run {run.id}: not stored; {hint}")
    g = run.g[f"analysis/{path}"]
    if g.attrs.get("status") == "complete":
        from gkin.store.arrays import StoreError
        from gkin.store.integrity import check_entry

        damaged = [p for p in check_entry(g, digests=False) if not p.startswith("no manifest")]
        if damaged:  # never served: zarr would read a missing chunk as zeros
            more = f" and {len(damaged) - 2} more" if len(damaged) > 2 else ""
            raise StoreError(
                f"entry = {path!r} of run {run.id}: damaged ({'; '.join(damaged[:2])}{more}); "
                "gkin analyze STORE recomputes it"
            )
    packed = dict(g.attrs.get("packed", {}))
    out = {}
    for name, a in g.arrays():
        if name in packed:
            block = a[...]
            out.update({q: block[i] for i, q in enumerate(packed[name])})
        else:
            out[name] = a[...]
    attrs = dict(g.attrs)
    out.update(attrs.get("scalars", {}))
    out["attrs"] = attrs
    return out
