"""How gkin writes an array: named dimensions, zstd with its frame checksum; the store's error."""

from __future__ import annotations

from zarr.codecs import ZstdCodec

# zstd with its frame checksum: a chunk altered on disk fails to decode instead of reading wrong
COMPRESSORS = (ZstdCodec(level=0, checksum=True),)


def new_array(group, name, shape, chunks, dtype, dims):
    """An array of a run: named dimensions, zstd with its checksum (``COMPRESSORS``)."""
    kw = {} if chunks is None else {"chunks": chunks}
    return group.create_array(
        name, shape=shape, dtype=dtype, dimension_names=tuple(dims), overwrite=True, compressors=COMPRESSORS, **kw
    )


class StoreError(ValueError):
    pass
