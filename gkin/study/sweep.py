"""Parameter sweeps on dask.distributed, resumable, into one zarr store.

- Default: a ``LocalCluster`` of processes, one single-threaded worker per core (a DEM run is
  fastest as one serialized Taichi kernel per worker). ``address`` (``--scheduler`` or the
  workflow's ``[cluster] address``) sends the same sweep to an existing dask cluster; the store
  must then be reachable from every worker (shared file system or object storage).
- One task per run, keyed by its run id; a branch task depends on its parent's task.
- Resume: runs complete in the store are not submitted; incomplete ones are redone from
  scratch. A run that raises is recorded ``failed`` (traceback in the store) and the others go
  on; ``retries`` re-submits failed tasks. A worker that dies mid-run has its task rescheduled
  by dask on another worker, and the run starts afresh there.
- Taichi is initialised once per worker process, by a worker plugin, on a dedicated thread that
  runs every gkin task of that worker (tasks carry the annotation ``executor="gkin-taichi"``).
- Progress: workers publish events (topic ``gkin-progress``) that the client turns into one bar
  for runs done/total and a line per running run (axial strain, ETA).
- After a run completes, on its worker, every selected analysis is evaluated on it. A run
  already complete whose analyses are missing, failed, left ``running`` or lost an array (a
  sweep killed between the run's completion and its analyses) gets them evaluated (status
  ``analysed``).
- The coordinator holds the store's lease (:mod:`gkin.store.lease`): a second sweep, run or analyze
  on the same local store fails at once with one line naming the holder. Every task writes for
  that lease: a worker checks that the coordinator still holds it before it marks a run or an
  entry complete, and the workers of a cluster the sweep made for itself exit as soon as the
  coordinator's process is gone (no orphan computes on after a SIGKILL).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from typing import Any

import dask
from distributed.diagnostics.plugin import WorkerPlugin

from gkin.core import config as config_mod
from gkin.errors import SurroundingsError
from gkin.study.workflow import Workflow

PROGRESS_TOPIC = "gkin-progress"
TASK_TOPIC = "gkin-task"


class SchedulerError(SurroundingsError):
    """The dask scheduler named by --scheduler or [cluster] address cannot be reached."""


_TAICHI_EXECUTOR = None  # one per worker process: Taichi allocates fields only on its init thread


def taichi_executor():
    global _TAICHI_EXECUTOR
    if _TAICHI_EXECUTOR is None:
        from concurrent.futures import ThreadPoolExecutor

        _TAICHI_EXECUTOR = ThreadPoolExecutor(max_workers=1, thread_name_prefix="gkin-taichi")
    return _TAICHI_EXECUTOR


class TaichiWorkerPlugin(WorkerPlugin):
    """``ti.init`` once per worker process, on a dedicated thread where every run then executes
    (Taichi refuses to allocate fields on any thread but the one that initialised it)."""

    name = "gkin-taichi"
    executor = "gkin-taichi"

    def __init__(self, arch: str = "cpu", threads: int = 1, precision: str = "f64", coordinator: tuple | None = None):
        self.arch, self.threads, self.precision = arch, threads, precision
        self.coordinator = coordinator  # (pid, host) of the sweep that made this (local) cluster

    def setup(self, worker) -> None:
        from gkin.engines.shared import backend

        pool = taichi_executor()
        worker.executors[self.executor] = pool
        pool.submit(backend.init, self.arch, self.threads, self.precision).result()
        if self.coordinator is not None:
            _watch_coordinator(*self.coordinator)


def _watch_coordinator(pid: int, host: str, every_s: float = 0.5) -> None:
    """A worker of a cluster a sweep made for itself ends with that sweep: once the coordinator's
    process is gone (killed, however; a LocalCluster's nannies live in it), the worker exits at
    once, whatever it was computing (an unfinished run stays incomplete, as after any kill; the lease check keeps a
    late one from being marked complete anyway)."""
    import socket
    import threading

    if host != socket.gethostname():
        return

    def watch():
        while True:
            time.sleep(every_s)
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                os._exit(3)
            except PermissionError:
                pass

    threading.Thread(target=watch, name="gkin-coordinator-watch", daemon=True).start()


def _publisher(run_id: str, every_s: float = 0.5):
    from distributed import get_worker

    worker = get_worker()
    last = [0.0]

    def publish(phase: str, info: dict) -> None:
        now = time.monotonic()
        if now - last[0] < every_s:
            return
        last[0] = now
        msg: dict[str, str | float] = {"run": run_id, "phase": phase}
        for k in ("axial_strain", "eta_s", "target", "steps", "total_steps", "stress_error"):
            if k in info and info[k] is not None:
                msg[k] = float(info[k])
        worker.log_event(PROGRESS_TOPIC, msg)

    return publish


def analysis_task(run_id: str, store: str, analysis: dict) -> dict:
    """On a worker: evaluate the missing analyses of a run already complete in the store."""
    from distributed import get_worker

    from gkin.analysis.evaluate import evaluate_run
    from gkin.store import lease

    lease.write_under(store, analysis.get("lease"))
    worker = get_worker()
    t = time.perf_counter()
    rows = evaluate_run(
        store,
        run_id,
        plugins=analysis.get("plugins") or None,
        modules=analysis.get("modules") or (),
        strain_window=analysis.get("strain_window"),
    )
    return {
        "run_id": run_id,
        "status": "analysed",
        "worker": worker.address,
        "wall_s": time.perf_counter() - t,
        "analyses": rows,
    }


def run_task(cfg_dict: dict, store: str, analysis: dict, *parents) -> dict:
    """The work of one run, on a worker: execute (unless complete), then evaluate analyses."""
    from distributed import get_worker

    from gkin.store import lease
    from gkin.study import execute

    lease.write_under(store, analysis.get("lease"))
    cfg = config_mod.from_dict(cfg_dict)
    run_id = cfg.run_id()
    worker = get_worker()
    worker.log_event(TASK_TOPIC, {"run": run_id, "worker": worker.address, "pid": os.getpid()})
    t = time.perf_counter()
    publish = _publisher(run_id)
    publish("start", {})  # the sample and the kernels come before the first consolidation report
    res = execute.run(cfg, store, progress=publish, extra_attrs={"worker": worker.address})
    out = {"run_id": run_id, "status": res.status, "worker": worker.address, "wall_s": time.perf_counter() - t}
    from gkin.analysis.evaluate import evaluate_run

    out["analyses"] = evaluate_run(
        store,
        run_id,
        plugins=analysis.get("plugins") or None,
        modules=analysis.get("modules") or (),
        strain_window=analysis.get("strain_window"),
    )
    worker.log_event(PROGRESS_TOPIC, {"run": run_id, "phase": "done"})
    return out


@dataclass
class SweepResult:
    rows: list[dict] = field(default_factory=list)  # run_id, kind, status, worker, wall_s, error
    submitted: int = 0  # runs computed
    analysed: int = 0  # complete runs whose missing analyses were evaluated
    broken: dict = field(default_factory=dict)  # run id → why its metadata cannot be read (redone if in the workflow)
    startup_s: float = 0.0
    wall_s: float = 0.0

    @property
    def failed(self) -> list[dict]:
        return [r for r in self.rows if r["status"] == "failed"]


def check_analyses(wf: Workflow) -> None:
    """Before anything is computed: every plugin and module [analysis] names exists
    (:class:`gkin.analysis.plugins.PluginError` otherwise), and every item [report] names is one."""
    from gkin.analysis import plugins as plugins_mod
    from gkin.analysis.evaluate import select
    from gkin.outputs.report import check_items

    regs = plugins_mod.registered(plugins_mod.manager(wf.analysis.modules))
    select(regs, list(wf.analysis.plugins) or None)
    external = {n for r in regs if r.plugin not in plugins_mod.BUILTIN_MODULES for n in (r.plugin, r.label)}
    check_items(wf.report_items, external, " in [report]")


def client_for(address: str | None = None, workers: int | None = None):
    """(client, local cluster or None): an existing scheduler at ``address``, else a LocalCluster
    of single-threaded worker processes (default one per core)."""
    from distributed import Client, LocalCluster

    if address:
        try:
            return Client(address, timeout="10s"), None
        except (OSError, ValueError, TypeError) as e:  # unreachable, refused, not an address
            raise SchedulerError(
                f"scheduler = {address!r}: cannot connect ({type(e).__name__}: "
                f"{str(e).splitlines()[0] if str(e) else 'no reply'})"
            ) from None
    cluster = LocalCluster(
        n_workers=workers or os.cpu_count() or 1,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        silence_logs=40,
    )
    return Client(cluster), cluster


def _store_path(path: str) -> str:
    return path if "://" in path else os.path.abspath(path)


def run_sweep(
    wf: Workflow,
    store: str | None = None,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    retries: int = 0,
    progress: bool = True,
    console=None,
) -> SweepResult:
    """Run every run of ``wf`` not yet complete in the store (and the missing analyses of the
    complete ones); returns the table of runs."""
    from gkin.store import check_store_path

    t0 = time.perf_counter()
    store = _store_path(store or wf.store)
    check_store_path(store)
    batch = None
    if scheduler is None and wf.cluster.batch:  # SLURM / PBS / subprocess jobs (gkin.study.clusters)
        from gkin.study import clusters

        batch = clusters.make(wf.cluster)
        scheduler = batch.scheduler_address  # from here, the same path as --scheduler
    address = scheduler or wf.cluster.address
    try:
        early = client_for(address) if address else None  # an unreachable scheduler writes nothing
        try:
            return _run_sweep(
                wf, store, early, t0, workers=workers, retries=retries, progress=progress, console=console
            )
        finally:
            if early is not None:
                early[0].close()
    finally:
        if batch is not None:
            batch.close()


def _run_sweep(wf, store, early, t0, *, workers, retries, progress, console) -> SweepResult:
    from distributed import as_completed

    from gkin.store import open_store

    st = open_store(store)
    if "workflow" not in st.root.attrs or st.root.attrs.get("workflow") != wf.text:
        st.root.attrs.update({"workflow": wf.text, "workflow_name": wf.name})
    complete = {r.id for r in st.runs() if r.complete}
    result = SweepResult(broken=dict(st.broken))
    todo = [s for s in wf.runs if s.run_id not in complete]
    from gkin.store import lease

    # the writes of every task are for the lease this coordinator holds (gkin.store.lease)
    held_at = lease.lease_path(store)
    analysis = {
        "plugins": list(wf.analysis.plugins),
        "modules": list(wf.analysis.modules),
        "strain_window": wf.analysis.strain_window,
        "lease": lease.holder_of(held_at) if lease.holds(held_at) else None,
    }
    # complete runs whose analyses are missing, failed, interrupted or incomplete get them evaluated
    from gkin.analysis import plugins as plugins_mod
    from gkin.analysis.evaluate import pending

    pm = plugins_mod.manager(analysis["modules"])
    unanalysed = []
    for s in wf.runs:
        if s.run_id not in complete:
            continue
        if pending(
            store, s.run_id, plugins=analysis["plugins"] or None, strain_window=analysis["strain_window"], pm=pm
        ):
            unanalysed.append(s)
        else:
            result.rows.append(
                {"run_id": s.run_id, "kind": s.kind, "status": "skipped", "worker": "", "wall_s": 0.0, "error": ""}
            )
    if not todo and not unanalysed:
        result.wall_s = time.perf_counter() - t0
        return result
    n_workers = workers or wf.cluster.workers or os.cpu_count() or 1  # a local cluster's (client_for's)
    if progress and console is not None:  # what the minutes before the first run's progress are
        if early is None:
            console.print(f"gkin: starting a local dask cluster of {n_workers} workers …")
        console.print(
            f"gkin: {len(todo)} runs and {len(unanalysed)} analyses to do; each worker compiles Taichi's "
            "kernels on its first run (tens of seconds)"
        )
    client, cluster = early or client_for(None, n_workers)
    try:
        be = (todo or unanalysed)[0].cfg.backend
        import socket

        mine = (os.getpid(), socket.gethostname()) if cluster is not None else None  # not a user's cluster
        client.register_plugin(TaichiWorkerPlugin(be.arch, be.threads, be.precision, coordinator=mine))
        result.startup_s = time.perf_counter() - t0
        futures: dict[str, Any] = {}  # run id → its future
        by_future = {}
        for spec in todo:  # parents come before their branches in the table
            deps = [futures[spec.parent]] if spec.parent in futures else []
            with dask.annotate(executor=TaichiWorkerPlugin.executor):
                fut = client.submit(
                    run_task,
                    config_mod.to_dict(spec.cfg),
                    store,
                    analysis,
                    *deps,
                    key=f"gkin-run-{spec.run_id}",
                    pure=False,
                    retries=retries,
                )
            futures[spec.run_id] = fut
            by_future[fut.key] = spec
        for spec in unanalysed:
            fut = client.submit(
                analysis_task,
                spec.run_id,
                store,
                analysis,
                key=f"gkin-analysis-{spec.run_id}",
                pure=False,
                retries=retries,
            )
            futures[spec.run_id] = fut
            by_future[fut.key] = spec
        result.submitted = len(todo)
        result.analysed = len(unanalysed)
        display = _SweepProgress(len(todo) + len(unanalysed), console) if progress else None
        if display:
            client.subscribe_topic(PROGRESS_TOPIC, display.event)
            display.start()
        try:
            for fut in as_completed(list(futures.values())):
                spec = by_future[fut.key]
                row = {"run_id": spec.run_id, "kind": spec.kind, "worker": "", "wall_s": 0.0, "error": ""}
                if fut.status == "finished":
                    out = fut.result()
                    row.update(
                        status="analysed" if out.get("status") == "analysed" else "complete",
                        worker=out["worker"],
                        wall_s=out["wall_s"],
                    )
                    bad = [a for a in out.get("analyses", []) if a.get("status") == "failed"]
                    if bad:
                        row["error"] = "analysis failed: " + ", ".join(a["name"] for a in bad)
                else:
                    exc = fut.exception()
                    row.update(status="failed", error=f"{type(exc).__name__}: {exc}".splitlines()[0][:300])
                result.rows.append(row)
                if display:
                    display.finished(spec.run_id, row["status"])
        finally:
            if display:
                display.stop()
                try:
                    client.unsubscribe_topic(PROGRESS_TOPIC)
                except Exception:
                    pass
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    # a run whose task failed before writing anything still shows as failed in the table;
    # one that raised inside the engine is already recorded failed in the store
    order = {s.run_id: i for i, s in enumerate(wf.runs)}
    result.rows.sort(key=lambda r: order.get(r["run_id"], 0))
    result.wall_s = time.perf_counter() - t0
    return result


class _SweepProgress:
    """One bar for runs done / total and one line per running run, fed by worker events."""

    def __init__(self, total: int, console=None):
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        self.p = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[info]}"),
            TimeElapsedColumn(),
            console=console,
        )
        self.total = self.p.add_task("runs", total=total, info="")
        self.lines: dict[str, Any] = {}

    def start(self):
        self.p.start()

    def stop(self):
        self.p.stop()

    def event(self, ev) -> None:
        _, msg = ev
        rid = msg.get("run")
        if msg.get("phase") == "done":
            return
        if rid not in self.lines:
            self.lines[rid] = self.p.add_task(f"  {rid}", total=1.0, info="")
        if msg.get("phase") == "start":
            info, done = "preparing: the sample, Taichi's kernels", 0.0
        elif msg.get("phase") == "consolidate":
            info = f"consolidating (σ error {msg.get('stress_error', float('nan')):.1%})"
            done = 0.0
        else:
            ea = msg.get("axial_strain", 0.0)
            eta = msg.get("eta_s")
            info = f"ε_a {ea:.2%}" + (f"  ETA {eta:.0f} s" if eta is not None else "")
            done = msg.get("steps", 0.0) / max(msg.get("total_steps", 1.0), 1.0)
        self.p.update(self.lines[rid], completed=done, info=info)

    def finished(self, run_id: str, status: str) -> None:
        self.p.advance(self.total)
        tid = self.lines.pop(run_id, None)
        if tid is not None:
            self.p.remove_task(tid)
