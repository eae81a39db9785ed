"""One writer per store at a time: a lease file beside a local store, locked by its holder.

``gkin sweep``, ``gkin run`` and ``gkin analyze`` hold the lease of their store while they run
(a sweep's workers write under their coordinator's lease). The lease is the file
``<store>.lease`` beside the store directory (so that zarr never sees it), named after the
store's *real* path: a store reached through a symlink, a relative path or a ``file://`` URL has
the one lease of the directory it is. Its holder keeps an exclusive ``flock`` on it for its
whole life and writes its pid, host, command and start time into it; a second writer fails at
once with one line naming the holder. The operating system releases the lock when the holder
exits, however it dies, so a dead holder's lease is free without any takeover: no two
processes can both hold it (whatever their number, tested). The lease file is removed on
release; a taker that locked a file just unlinked by its releasing holder sees another inode at
the path and tries again.

Object-store URLs (``s3://…``) have no lease: object stores offer no atomic create or lock;
one writer at a time is then the user's to ensure (see the README).
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import sys
import time
from contextlib import contextmanager
from urllib.parse import unquote, urlparse

from gkin.errors import SurroundingsError

_HELD: dict[str, int] = {}  # lease path → the open descriptor whose lock is the lease


class StoreBusy(SurroundingsError):
    """Another gkin process writes into this store."""


def local_path(store: str) -> str | None:
    """The directory a store is on this machine (``file://`` URLs included), None for an object store."""
    if store.startswith("file://"):
        return unquote(urlparse(store).path)
    if "://" in store:
        return None
    return store


def lease_path(store: str) -> str | None:
    """``<real path of the store>.lease``; None for an object store."""
    local = local_path(store)
    if local is None:
        return None
    return os.path.realpath(os.path.abspath(local)).rstrip(os.sep) + ".lease"


def _holder(path: str) -> dict:
    try:
        with open(path, encoding="utf-8") as f:
            h = json.load(f)
            return h if isinstance(h, dict) else {}
    except (OSError, ValueError):
        return {}


def _describe(holder: dict) -> str:
    if not holder:
        return "another process (its lease names no holder yet)"
    since = holder.get("since")
    when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(since)) if isinstance(since, (int, float)) else "?"
    return f"{holder.get('command', 'gkin')} (pid {holder.get('pid', '?')} on {holder.get('host', '?')}, since {when})"


def acquire(store: str, command: str) -> str | None:
    """Take the lease of a local store; returns its path (None for object stores)."""
    path = lease_path(store)
    if path is None:
        return None
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    me = {"pid": os.getpid(), "host": socket.gethostname(), "command": command, "since": time.time(), "argv": sys.argv}
    for _ in range(20):
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:  # a directory, a dangling or unreadable path
            raise StoreBusy(
                f"store = {store!r}: its lease {path} cannot be opened as a file ({e.strerror}); "
                "remove it if no gkin process uses this store"
            ) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise StoreBusy(f"store = {store!r}: in use by {_describe(_holder(path))}; wait for it to finish") from None
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if not same:  # locked a file its releasing holder had just unlinked: the lease is the new one
            os.close(fd)
            continue
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(me).encode(), 0)
        _HELD[path] = fd
        return path
    raise StoreBusy(f"store = {store!r}: could not take its lease {path} (other processes keep taking it)")


def holds(path: str | None) -> bool:
    """Whether this process still holds the lease ``path`` (its locked file is still the lease)."""
    fd = _HELD.get(path) if path is not None else None
    if path is None or fd is None:
        return False
    try:
        return os.stat(path).st_ino == os.fstat(fd).st_ino
    except OSError:
        return False


_UNDER: dict[str, dict] = {}  # lease path → the holder this (worker) process writes for


def write_under(store: str, holder: dict | None) -> None:
    """In a sweep's worker: the writes into ``store`` are for ``holder`` (the coordinator's lease
    content, :func:`holder_of`); :func:`check_writer` then refuses them once it no longer holds it."""
    path = lease_path(store)
    if path is not None and holder:
        _UNDER[path] = {k: holder.get(k) for k in ("pid", "host", "since")}


def holder_of(path: str | None) -> dict | None:
    """What the lease at ``path`` says of its holder (None without a lease)."""
    return None if path is None else _holder(path)


def check_writer(store: str) -> None:
    """Raise :class:`StoreBusy` unless this process may still mark things complete in ``store``:
    it holds the store's lease, or it writes for the holder that still does. (A process that
    neither holds nor writes for a lease — the Python API without a command — is not checked.)"""
    path = lease_path(store)
    if path is None:
        return
    if path in _HELD:
        if not holds(path):
            raise StoreBusy(
                f"store = {store!r}: this process no longer holds its lease {path}; nothing more is marked complete"
            )
        return
    want = _UNDER.get(path)
    if want is None:
        return
    h = _holder(path)
    if {k: h.get(k) for k in want} != want:
        raise StoreBusy(
            f"store = {store!r}: the sweep this worker writes for ({_describe(want)}) no longer holds "
            "its lease; nothing is marked complete"
        )


def release(path: str | None) -> None:
    if path is None:
        return
    fd = _HELD.pop(path, None)
    if fd is None:
        return
    try:
        if os.stat(path).st_ino == os.fstat(fd).st_ino:
            os.remove(path)
    except OSError:
        pass
    os.close(fd)  # the lock goes with it


@contextmanager
def held(store: str, command: str):
    """Hold the store's lease for the duration of the block."""
    path = acquire(store, command)
    try:
        yield path
    finally:
        release(path)
