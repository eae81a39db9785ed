"""How gkin writes an array: named dimensions, zstd with its frame checksum; the store's error."""

from __future__ import annotations

import zarr
from zarr.codecs import ZstdCodec

from gkin.errors import InputError

# zstd with its frame checksum: a chunk altered on disk fails to decode instead of reading wrong
COMPRESSORS = (ZstdCodec(level=0, checksum=True),)


def new_array(group, name, shape, chunks, dtype, dims):
    """An array of a run: named dimensions, zstd with its checksum (``COMPRESSORS``)."""
    kw = {} if chunks is None else {"chunks": chunks}
    return group.create_array(
        name, shape=shape, dtype=dtype, dimension_names=tuple(dims), overwrite=True, compressors=COMPRESSORS, **kw
    )


class StoreError(InputError):
    pass


def array_at(group: zarr.Group, path: str) -> zarr.Array:
    """The array at ``path`` in ``group`` (KeyError if nothing is there; StoreError if a group is)."""
    node = group[path]
    if not isinstance(node, zarr.Array):
        raise StoreError(f"{group.path}/{path}: a group where gkin keeps an array (not gkin's layout, or damaged)")
    return node


def group_at(group: zarr.Group, path: str) -> zarr.Group:
    """The group at ``path`` in ``group`` (KeyError if nothing is there; StoreError if an array is)."""
    node = group[path]
    if not isinstance(node, zarr.Group):
        raise StoreError(f"{group.path}/{path}: an array where gkin keeps a group (not gkin's layout, or damaged)")
    return node
