"""Run one biaxial test (or branch) into a store: config → engine → store.

This is the unit of work of ``gkin run`` and of each task of ``gkin sweep``. Everything that can
be wrong with the input is checked before the store is touched; once the run's group exists, it
is ``running`` until its last frame is flushed (then ``complete``), or ``failed`` with the
traceback if anything raised, including an interrupt.
"""

from __future__ import annotations

import dataclasses
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass

from gkin.core import config as config_mod
from gkin.core.config import ConfigError, RunConfig
from gkin.store import StoreError, check_store_path, lease, open_store

Progress = Callable[[str, dict], None]


@dataclass(frozen=True)
class RunResult:
    run_id: str
    status: str  # complete | skipped
    timings: dict


def branch_config(
    store_path: str,
    parent_id: str,
    frame: int,
    condition: str,
    increment: float = 0.01,
    frame_every: float | None = None,
    backend: config_mod.Backend | None = None,
) -> RunConfig:
    """The configuration of a child run of a stored parent: its parameters plus [branch]."""
    from gkin.study.workflow import branch_of

    check_store_path(store_path)
    try:
        store = open_store(store_path, mode="r")
    except StoreError:
        raise  # already one line naming the store
    except Exception as e:  # not a zarr store at all
        raise StoreError(f"store = {store_path!r}: cannot be opened ({e})") from None
    parent = store.run(parent_id)
    if not parent.complete:
        raise StoreError(f"branch = {parent_id!r}: parent run is {parent.status}, not complete")
    n = parent.n_frames
    if not 0 <= frame < n:
        raise ConfigError(f"frame = {frame} in --branch {parent_id}:{frame}: must be in [0, {n - 1}]")
    if condition not in config_mod.ROTATION_CONDITIONS:
        allowed = ", ".join(repr(c) for c in config_mod.ROTATION_CONDITIONS)
        raise ConfigError(f"condition = {condition!r}: must be one of {allowed}")
    pcfg = dataclasses.replace(config_mod.from_dict(dict(parent.params)), backend=backend or config_mod.Backend())
    return branch_of(pcfg, parent_id, frame, condition, increment, frame_every)


def _branch_parent(cfg: RunConfig, store_path: str):
    """The stored parent of a branch, checked: complete, and with the branch's parameters (a
    branch continues its parent's sample: a [branch] table in a run file with other parameters
    would run the parent's grains and store the file's parameters as its own)."""
    b = cfg.branch
    assert b is not None, "a branch's configuration has a [branch] table"
    parent = open_store(store_path, mode="r").run(b.parent)
    if not parent.complete:
        raise StoreError(f"parent = {b.parent!r} in [branch]: the parent run is {parent.status}, not complete")
    if not 0 <= b.frame < parent.n_frames:
        raise ConfigError(
            f"frame = {b.frame} in [branch]: the parent {b.parent} stores frames 0 to {parent.n_frames - 1}"
        )
    start = float(parent.series("axial_strain")[b.frame])
    if start + b.increment >= 1.0:
        raise ConfigError(
            f"increment = {b.increment!r} in [branch]: the parent's frame {b.frame} is at axial strain "
            f"{start:.4g}, so the branch would end at {start + b.increment:.4g}; it must end below 1 "
            f"(increment < {1.0 - start:.4g})"
        )

    def physics(d):
        flat = config_mod.flatten({k: v for k, v in d.items() if k != "branch"})
        flat.pop("compression.condition", None)  # the branch's own condition is in [branch]
        return flat

    # the parent's as branch_config reads them (defaults of keys newer than its store filled in)
    mine, theirs = physics(cfg.physics_dict()), physics(config_mod.from_dict(dict(parent.params)).physics_dict())
    diff = [
        f"{k} = {mine.get(k)!r} (the parent's: {theirs.get(k)!r})"
        for k in sorted(set(mine) | set(theirs))
        if mine.get(k) != theirs.get(k)
    ]
    if diff:
        raise ConfigError(
            f"parent = {b.parent!r} in [branch]: a branch runs its parent's sample and parameters; "
            f"this configuration differs in {'; '.join(diff[:4])}"
            + (f" and {len(diff) - 4} more" if len(diff) > 4 else "")
        )
    return parent


def memory_estimate(cfg: RunConfig) -> int:
    """Bytes a run needs by gkin's own estimate: N × (neighbour capacity × 96 B + 2 KiB) —
    the neighbour list with its contact history, plus the per-grain state and frame buffers."""
    from gkin.engines.shared.broadphase import pair_capacity_per_grain

    s = cfg.sample
    cap = pair_capacity_per_grain(s.d_min / 2, s.d_max / 2, 0.2 * s.d_max)
    return int(s.n_grains * (cap * 96 + 2048))


def _check_memory(cfg: RunConfig) -> None:
    import os

    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return
    need = memory_estimate(cfg)
    if need > 0.8 * total:
        raise ConfigError(
            f"n_grains = {cfg.sample.n_grains} in [sample]: needs about {need / 2**30:.1f} GiB by "
            f"gkin's estimate, more than 80 % of this machine's {total / 2**30:.1f} GiB"
        )


def run(
    cfg: RunConfig,
    store_path: str,
    *,
    progress: Progress | None = None,
    force: bool = False,
    extra_attrs: dict | None = None,
) -> RunResult:
    """Run ``cfg`` into the store unless a complete run with the same id is there already."""
    from gkin.engines.shared import backend
    from gkin.engines.shared.biaxial import BiaxialTest

    check_store_path(store_path)
    _check_memory(cfg)
    backend.from_config(cfg.backend)
    run_id = cfg.run_id()
    parent_state = None
    if cfg.branch is not None:
        src = _branch_parent(cfg, store_path)
        parent_state = (src.grains(), src.attrs["reference"], src.state(cfg.branch.frame))
    store = open_store(store_path, mode="a")
    exists = run_id in store and store.run(run_id).complete
    if exists and not force:
        return RunResult(run_id, "skipped", {})
    attrs = {
        "params": cfg.physics_dict(),
        "backend": config_mod.to_dict(cfg.backend),
        "engine": cfg.engine,
        "parent": None,
        "error": None,
        **(extra_attrs or {}),
    }
    if cfg.branch is not None:
        attrs["parent"] = {"run_id": cfg.branch.parent, "frame": cfg.branch.frame}
    # --force on a complete run: the replacement is written beside it and swapped in at
    # completion, so that a kill leaves the old run (and its analyses) as they were
    replacing = exists and force
    writer = store.create_replacement(run_id, attrs) if replacing else store.create_run(run_id, attrs)
    test = BiaxialTest(cfg, progress=progress or (lambda phase, info: None))
    t0 = time.perf_counter()
    try:
        if parent_state is None:
            timings = test.run(writer)
        else:
            timings = test.branch(writer, *parent_state)
        timings["wall_s"] = time.perf_counter() - t0
        writer.set(loading=test.loading(), **({"preparation": test.prepared} if test.prepared else {}))
        lease.check_writer(store_path)  # never marked complete by a writer whose sweep lost the store
        writer.complete(timings=timings)
        if replacing:
            store.commit_replacement(run_id)
    except lease.StoreBusy:
        raise  # not this writer's store any more: nothing written
    except BaseException as e:
        msg = "interrupted" if isinstance(e, KeyboardInterrupt) else traceback.format_exc()
        writer.fail(msg)
        raise
    finally:
        test.release()
    return RunResult(run_id, "complete", timings)
