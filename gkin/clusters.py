"""Batch clusters for the sweep: SLURM and PBS through dask-jobqueue (and the same machinery with
local subprocess jobs), from the workflow's ``[cluster]`` table (:class:`gkin.workflow.Cluster`).

A batch cluster starts its own scheduler here and submits jobs, each of ``cores`` cores running
``processes`` single-threaded workers (a DEM or CD run is one serialized Taichi kernel: one run
per worker, one thread each); ``jobs`` fixes their number, ``min_jobs``/``max_jobs`` let dask
scale between them with the queue of runs. The sweep then connects to the cluster's scheduler
address exactly as to ``--scheduler``: the same code path from there on. Jobs' workers must see
the store (a shared file system, or an object store URL).
"""

from __future__ import annotations


def _class(kind: str):
    if kind == "slurm":
        from dask_jobqueue import SLURMCluster

        return SLURMCluster
    if kind == "pbs":
        from dask_jobqueue import PBSCluster

        return PBSCluster
    if kind == "subprocess":
        from dask_jobqueue.local import LocalCluster

        return LocalCluster
    raise ValueError(f"kind = {kind!r} in [cluster]: not a batch cluster")


def make(spec, *, scale: bool = True):
    """The dask-jobqueue cluster of ``spec`` (a :class:`gkin.workflow.Cluster` with a batch
    ``kind``), scaled to its jobs (or adaptive) unless ``scale`` is False."""
    kw = {"cores": spec.cores, "processes": spec.processes or spec.cores, "memory": spec.memory,
          "job_script_prologue": list(spec.prologue), "scheduler_options": {"dashboard_address": None},
          "worker_extra_args": ["--nthreads", "1"]}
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
