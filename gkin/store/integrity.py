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

Every analysis entry records its own manifest the same way when it completes (its arrays'
metadata and chunks, in the entry's ``manifest`` attr): :func:`check_entry`. An entry that lost
or changed a chunk is not current (``gkin analyze`` recomputes it), is refused when read (one
line naming it), and ``gkin verify`` names it (CRCs included).
"""

from __future__ import annotations

import json
import zlib

from zarr.core.buffer import default_buffer_prototype
from zarr.core.sync import sync


async def _keys(store, prefix):
    return [k async for k in store.list_prefix(prefix)]


def _own_keys(group, *, entry: bool = False) -> tuple[str, list[str]]:
    """The keys of a run's group below its own zarr.json (which holds the manifest), the analyses
    excepted; with ``entry``, of an analysis entry's group (its arrays' metadata and chunks)."""
    prefix = group.path.rstrip("/") + "/"
    keys = sync(_keys(group.store, prefix))
    own = sorted(k[len(prefix) :] for k in keys)
    return prefix, [k for k in own if k != "zarr.json" and (entry or not k.startswith("analysis/"))]


def _read(store, key: str) -> bytes | None:
    buf = sync(store.get(key, prototype=default_buffer_prototype()))
    return None if buf is None else buf.to_bytes()


def manifest(group, *, entry: bool = False) -> dict[str, list[int]]:
    """{key relative to the group: [size, crc32]} of every stored key of a run's group (the
    analyses excepted), or with ``entry`` of an analysis entry's group (its arrays)."""
    prefix, keys = _own_keys(group, entry=entry)
    out = {}
    for k in keys:
        data = _read(group.store, prefix + k)
        if data is not None:
            out[k] = [len(data), zlib.crc32(data)]
    return out


def check_run(group, *, digests: bool = True, entry: bool = False) -> list[str]:
    """Problems of a complete run (or with ``entry`` of a complete analysis entry) against its
    manifest (empty: intact). ``digests=False`` checks presence and sizes only (a listing, and
    the metadata read: no chunk read)."""
    man = group.attrs.get("manifest")
    if not isinstance(man, dict) or not all(isinstance(v, list) and len(v) == 2 for v in man.values()):
        return ["no manifest (written before gkin recorded one): cannot be verified"]
    prefix, keys = _own_keys(group, entry=entry)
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
                problems.append(
                    f"truncated {k} ({len(data)} of {size} bytes)"
                    if len(data) < size
                    else f"altered {k} ({len(data)} bytes, was {size})"
                )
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
                problems.append(
                    f"truncated {k} ({size_now} of {size} bytes)"
                    if size_now < size
                    else f"altered {k} ({size_now} bytes, was {size})"
                )
    for k in sorted(present - set(man)):
        problems.append(f"unexpected {k}")
    return problems


def check_entry(group, *, digests: bool = True) -> list[str]:
    """Problems of a complete analysis entry against the manifest its completion recorded."""
    return check_run(group, digests=digests, entry=True)


def check_entries(run_group, *, digests: bool = True) -> list[str]:
    """Problems of every complete analysis entry of a run, each named ``analysis/<path>: …``."""
    if "analysis" not in run_group:
        return []
    out: list = []

    def walk(g, path):
        if g.attrs.get("status") == "complete":
            out.extend(f"analysis/{path}: {p}" for p in check_entry(g, digests=digests))
            return
        if "status" in g.attrs:
            return
        for name, sub in sorted(g.groups()):
            walk(sub, f"{path}/{name}" if path else name)

    walk(run_group["analysis"], "")
    return out


def _size(store, key: str) -> int | None:
    getsize = getattr(store, "getsize", None)
    if getsize is None:
        return None
    try:
        return int(sync(getsize(key)))
    except Exception:
        return None


def metadata_problem(group) -> str | None:
    """The first array or group metadata of a run (its analyses excepted) that is not what gkin
    writes: not JSON, an array without a data type, a shape that is not a list of sizes, or one
    that declares more bytes than this machine has memory (read before any chunk is, so that no
    declared size is ever allocated). None: every metadata file is sound."""
    import os

    try:
        memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        memory = 1 << 36
    prefix, keys = _own_keys(group)
    for k in keys:
        if not k.endswith("zarr.json"):
            continue
        data = _read(group.store, prefix + k)
        if data is None:
            continue
        if len(data) > 1 << 20:
            return f"{k} is {len(data)} bytes, not the metadata of an array"
        try:
            meta = json.loads(data)
        except ValueError:
            return f"{k} is not JSON"
        if not isinstance(meta, dict):
            return f"{k} is not a metadata table"
        if meta.get("node_type") != "array":
            continue
        shape = meta.get("shape")
        if not isinstance(meta.get("data_type"), str):
            return f"{k} has no data_type"
        if not isinstance(shape, list) or not all(
            isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape
        ):
            return f"{k} declares shape {str(shape)[:40]}, not a list of sizes"
        size = 8
        for n in shape:
            size *= n
        if size > memory:
            return f"{k} declares shape {shape}: {size:.3g} bytes, more than this machine's memory ({memory:.3g})"
    return None


def outside_links(path: str, limit: int = 3) -> list[tuple[str, str]]:
    """Symbolic links inside the local store at ``path`` that lead out of its tree (to a run, a
    group, a chunk elsewhere, or nowhere): [(link relative to the store, its target)], at most
    ``limit``. A walk of the directories (links not followed): what a store holds is read and
    written only inside its own tree."""
    import os

    root = os.path.realpath(path)
    found: list[tuple[str, str]] = []
    stack = [root]
    while stack and len(found) < limit:
        d = stack.pop()
        try:
            entries = list(os.scandir(d))
        except OSError:
            continue
        for e in entries:
            if e.is_symlink():
                target = os.path.realpath(e.path)
                if os.path.commonpath([root, target]) != root or not os.path.exists(target):
                    found.append((os.path.relpath(e.path, root), os.readlink(e.path)))
            elif e.is_dir(follow_symlinks=False):
                stack.append(e.path)
    return found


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
