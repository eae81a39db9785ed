"""What a complete run holds, and whether it still does.

Chunks are written with zstd's frame checksum (``gkin.store.COMPRESSORS``): an altered chunk
fails to decode when read (a damaged-store error), never reads as other numbers. When a run is
marked complete its writer also records a **manifest** (run attr ``manifest``): every
stored key of the run's group — array metadata and chunks, the analyses and the run's own
``zarr.json`` excepted — with its size in bytes and CRC-32. Zarr reads a missing chunk as its
fill value (zeros) and cannot tell a deleted chunk from an empty one; the manifest can:

- :func:`check_run` lists what is missing, truncated, altered (size or CRC) or unexpected, and
  metadata that does not parse;
- ``gkin verify STORE`` runs it on every complete run (CRCs included) and exits 1 on a problem;
- ``gkin analyze`` / ``gkin sweep`` check presence and sizes (no CRCs: cheap) before analysing a
  run, and record the analysis as failed, naming the damaged keys, instead of analysing zeros.
"""

from __future__ import annotations

import json
import zlib

from zarr.core.buffer import default_buffer_prototype
from zarr.core.sync import sync


async def _keys(store, prefix):
    return [k async for k in store.list_prefix(prefix)]


def _own_keys(group) -> tuple[str, list[str]]:
    prefix = group.path.rstrip("/") + "/"
    keys = sync(_keys(group.store, prefix))
    own = sorted(k[len(prefix):] for k in keys)
    return prefix, [k for k in own if k != "zarr.json" and not k.startswith("analysis/")]


def _read(store, key: str) -> bytes | None:
    buf = sync(store.get(key, prototype=default_buffer_prototype()))
    return None if buf is None else buf.to_bytes()


def manifest(group) -> dict[str, list[int]]:
    """{key relative to the run: [size, crc32]} of every stored key of a run's group."""
    prefix, keys = _own_keys(group)
    out = {}
    for k in keys:
        data = _read(group.store, prefix + k)
        if data is not None:
            out[k] = [len(data), zlib.crc32(data)]
    return out


def check_run(group, *, digests: bool = True) -> list[str]:
    """Problems of a complete run against its manifest (empty: intact). ``digests=False``
    checks presence and sizes only (a listing, no chunk read)."""
    man = group.attrs.get("manifest")
    if not isinstance(man, dict):
        return ["no manifest (written before gkin recorded one): cannot be verified"]
    prefix, keys = _own_keys(group)
    problems = []
    present = set(keys)
    for k, (size, crc) in sorted(man.items()):
        if k not in present:
            problems.append(f"missing {k}")
            continue
        if digests or k.endswith("zarr.json"):
            data = _read(group.store, prefix + k)
            if data is None:
                problems.append(f"missing {k}")
            elif len(data) != size:
                problems.append(f"truncated {k} ({len(data)} of {size} bytes)" if len(data) < size
                                else f"altered {k} ({len(data)} bytes, was {size})")
            elif zlib.crc32(data) != crc:
                problems.append(f"altered {k} (CRC-32 differs)")
            elif k.endswith("zarr.json"):
                try:
                    json.loads(data)
                except ValueError:
                    problems.append(f"bad metadata {k} (not JSON)")
        else:
            size_now = _size(group.store, prefix + k)
            if size_now is not None and size_now != size:
                problems.append(f"truncated {k} ({size_now} of {size} bytes)" if size_now < size
                                else f"altered {k} ({size_now} bytes, was {size})")
    for k in sorted(present - set(man)):
        problems.append(f"unexpected {k}")
    return problems


def _size(store, key: str) -> int | None:
    getsize = getattr(store, "getsize", None)
    if getsize is None:
        return None
    try:
        return int(sync(getsize(key)))
    except Exception:
        return None


CONTENT_GROUPS = ("grains", "frames", "contacts", "wall_contacts", "solver")
CONTENT_ATTRS = ("params", "reference", "parent")


def content_digest(run_group) -> str:
    """SHA-256 of what a run *is*: every decoded array of its grains, frames, contacts, wall
    contacts and solver diagnostics (name, dtype, shape, bytes) and its parameters, reference and
    parent; not how it is encoded (compressor, chunking) nor when or where it ran (timings,
    versions, host). Two runs of one configuration and seed have the same digest exactly when
    they are the same trajectory bit for bit."""
    import hashlib

    import numpy as np

    h = hashlib.sha256()
    for grp in CONTENT_GROUPS:
        g = run_group[grp]
        for name in sorted(g.array_keys()):
            a = np.ascontiguousarray(g[name][...])
            h.update(f"{grp}/{name}{a.dtype}{a.shape}".encode())
            h.update(a.tobytes())
    attrs = dict(run_group.attrs)
    h.update(json.dumps({k: attrs.get(k) for k in CONTENT_ATTRS}, sort_keys=True).encode())
    return h.hexdigest()
