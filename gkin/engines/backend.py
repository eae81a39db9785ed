"""Taichi set-up: exactly one ``ti.init`` per process.

``init(arch, threads, precision)`` is idempotent for the same settings; asking for different
settings later in the same process is an error (Taichi cannot be re-initialised without
invalidating every field). ``arch="gpu"`` on a machine without a GPU is a clear error, not a
silent fall-back to the CPU.
"""

from __future__ import annotations

import os

_STATE: dict | None = None


class BackendError(RuntimeError):
    pass


def init(arch: str = "cpu", threads: int = 1, precision: str = "f64") -> dict:
    """Initialise Taichi once for this process and return the settings in force."""
    global _STATE
    want = {"arch": arch, "threads": int(threads), "precision": precision}
    if _STATE is not None:
        if _STATE != want:
            raise BackendError(
                f"taichi already initialised in this process with {_STATE}; cannot switch to {want}"
            )
        return _STATE
    import taichi as ti

    fp = {"f64": ti.f64, "f32": ti.f32}[precision]
    if arch == "gpu":
        ti.init(arch=ti.gpu, default_fp=fp, log_level=ti.WARN)
        if ti.lang.impl.current_cfg().arch not in (ti.cuda, ti.vulkan, ti.metal, ti.amdgpu, ti.opengl):
            ti.reset()
            raise BackendError("arch = 'gpu' in [backend]: no GPU backend is available on this machine (use 'cpu')")
    elif arch == "cpu":
        ti.init(arch=ti.cpu, cpu_max_num_threads=int(threads), default_fp=fp, log_level=ti.WARN)
    else:
        raise BackendError(f"arch = {arch!r} in [backend]: must be one of 'cpu', 'gpu'")
    _STATE = want
    return _STATE


def current() -> dict | None:
    """The settings Taichi was initialised with in this process, or None."""
    return _STATE


def from_config(backend) -> dict:
    return init(backend.arch, backend.threads, backend.precision)
