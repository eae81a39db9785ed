"""One writer per store at a time: a lease file beside a local store.

``gkin sweep``, ``gkin run`` and ``gkin analyze`` hold the lease of their store while they run
(a sweep's workers write under their coordinator's lease). The lease is the file
``<store>.lease`` (beside the store directory, so that zarr never sees it), created atomically
(``O_CREAT | O_EXCL``) and holding the holder's pid, host, command and start time; the holder
touches it every ``HEARTBEAT_S``. A second writer fails at once with one line naming the holder.
A lease is stale — and taken over — when its holder is on this host and its pid is gone, or
when it has not been touched for ``STALE_S`` (a holder on another host that died).

Stores given as URLs (``s3://…``) have no lease: object stores offer no atomic
create; one writer at a time is then the user's to ensure (see the README).
"""

from __future__ import annotations

import json
import os
import socket
import sys
import threading
import time
from contextlib import contextmanager

HEARTBEAT_S = 10.0
STALE_S = 120.0


class StoreBusy(RuntimeError):
    """Another gkin process writes into this store."""


def lease_path(store: str) -> str:
    return os.path.abspath(store).rstrip(os.sep) + ".lease"


def _holder(path: str) -> dict:
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except (OSError, ValueError):
        return {}


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _stale(path: str, holder: dict) -> bool:
    try:
        age = time.time() - os.path.getmtime(path)
    except OSError:
        return True
    if holder.get("host") == socket.gethostname() and isinstance(holder.get("pid"), int):
        return not _alive(holder["pid"])
    return age > STALE_S


def _describe(holder: dict) -> str:
    since = holder.get("since")
    when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(since)) if isinstance(since, (int, float)) else "?"
    return f"{holder.get('command', 'gkin')} (pid {holder.get('pid', '?')} on {holder.get('host', '?')}, since {when})"


def acquire(store: str, command: str) -> str | None:
    """Take the lease of a local store; returns its path (None for URL stores)."""
    if "://" in store:
        return None
    path = lease_path(store)
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    me = {"pid": os.getpid(), "host": socket.gethostname(), "command": command, "since": time.time(),
          "argv": sys.argv}
    for _ in range(2):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            holder = _holder(path)  # {} while its maker has created it but not yet written it
            if not _stale(path, holder):  # an unreadable lease is stale only once untouched for STALE_S
                raise StoreBusy(f"store = {store!r}: in use by {_describe(holder)}; wait for it to finish, "
                                f"or delete {path} if that process is gone") from None
            try:  # stale (or unreadable and untouched): take it over
                os.remove(path)
            except FileNotFoundError:
                pass
            continue
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(me, f)
        return path
    raise StoreBusy(f"store = {store!r}: could not take its lease {path} (another process keeps taking it)")


def release(path: str | None) -> None:
    if path is None:
        return
    holder = _holder(path)
    if holder.get("pid") == os.getpid() and holder.get("host") == socket.gethostname():
        try:
            os.remove(path)
        except FileNotFoundError:
            pass


@contextmanager
def held(store: str, command: str):
    """Hold the store's lease (with a heartbeat) for the duration of the block."""
    path = acquire(store, command)
    stop = threading.Event()

    def beat():
        while not stop.wait(HEARTBEAT_S):
            try:
                os.utime(path)
            except OSError:
                return

    t = None
    if path is not None:
        t = threading.Thread(target=beat, name="gkin-lease", daemon=True)
        t.start()
    try:
        yield path
    finally:
        stop.set()
        if t is not None:
            t.join(timeout=1.0)
        release(path)
