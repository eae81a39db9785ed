"""Batch clusters for the sweep: SLURM and PBS through dask-jobqueue (and the same machinery with
local subprocess jobs), from the workflow's ``[cluster]`` table (:class:`gkin.study.workflow.Cluster`).

A batch cluster starts its own scheduler here and submits jobs, each of ``cores`` cores running
``processes`` single-threaded workers (a DEM or CD run is one serialized Taichi kernel: one run
per worker, one thread each); ``jobs`` fixes their number, ``min_jobs``/``max_jobs`` let dask
scale between them with the queue of runs. The sweep then connects to the cluster's scheduler
address exactly as to ``--scheduler``: the same code path from there on. Jobs' workers must see
the store (a shared file system, or an object store URL).
"""

from __future__ import annotations

_CLASSES = {
    "slurm": ("dask_jobqueue", "SLURMCluster"),
    "pbs": ("dask_jobqueue", "PBSCluster"),
    "subprocess": ("dask_jobqueue.local", "LocalCluster"),
}


def _class(kind: str):
    """dask-jobqueue's cluster class for ``kind``. Importing dask_jobqueue sets the process's
    SIGINT handler to ``sys.exit()`` (its runner module, meant for the processes it starts): Ctrl-C
    of ``gkin sweep`` would then exit 0 and say nothing of what is kept. The handler this process
    had is put back."""
    import signal
    import threading

    from gkin.core.extras import need

    if kind not in _CLASSES:
        raise ValueError(f"kind = {kind!r} in [cluster]: not a batch cluster")
    module, name = _CLASSES[kind]
    main = threading.current_thread() is threading.main_thread()
    before = signal.getsignal(signal.SIGINT) if main else None
    try:
        return getattr(need(module, "hpc", f"kind = {kind!r} in [cluster]"), name)
    finally:
        if before is not None:  # None: a handler not set from Python, which cannot be put back
            signal.signal(signal.SIGINT, before)


def make(spec, *, scale: bool = True):
    """The dask-jobqueue cluster of ``spec`` (a :class:`gkin.study.workflow.Cluster` with a batch
    ``kind``), scaled to its jobs (or adaptive) unless ``scale`` is False."""
    kw = {
        "cores": spec.cores,
        "processes": spec.processes or spec.cores,
        "memory": spec.memory,
        "job_script_prologue": list(spec.prologue),
        "scheduler_options": {"dashboard_address": None},
        "worker_extra_args": ["--nthreads", "1"],
    }
    for key in ("walltime", "queue", "account", "interface", "local_directory"):
        if getattr(spec, key) is not None:
            kw[key] = getattr(spec, key)
    if spec.kind == "subprocess":
        kw.pop("worker_extra_args")
    cluster = _class(spec.kind)(**kw)
    if scale:
        if spec.min_jobs is not None:
            cluster.adapt(minimum_jobs=spec.min_jobs, maximum_jobs=spec.max_jobs)
        else:
            cluster.scale(jobs=spec.jobs or 1)
    return cluster


def job_script(spec) -> str:
    """The batch script one job of ``spec`` would be submitted with (nothing is submitted)."""
    cluster = make(spec, scale=False)
    try:
        return cluster.job_script()
    finally:
        cluster.close()
