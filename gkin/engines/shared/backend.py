"""Taichi set-up: exactly one ``ti.init`` per process.

``init(arch, threads, precision)`` is idempotent for the same settings; asking for different
settings later in the same process is an error (Taichi cannot be re-initialised without
invalidating every field). ``arch="gpu"`` on a machine without a GPU is a clear error, not a
silent fall-back to the CPU.

The environment variable ``GKIN_COMPILE`` chooses how kernels are compiled: ``optimized`` (the
default) or ``fast`` (LLVM without its optimisation passes, Taichi's ``opt_level=0``). Measured on
400 disks (2-core AMD EPYC, one thread): the DEM's kernels compile in 5.4 s instead of 17 s and
run 1.28x slower. The arithmetic is the same IEEE arithmetic (fast_math off, no contraction), so
the bits are the same: the test suite runs with ``fast`` and ``tests/test_reproducible.py``
checks digests recorded with ``optimized``. Short runs (tests, a few thousand steps) gain; long
ones do not.
"""

from __future__ import annotations

import os

from gkin.errors import InputError

_STATE: dict | None = None


class BackendError(InputError):
    pass


def init(arch: str = "cpu", threads: int = 1, precision: str = "f64") -> dict:
    """Initialise Taichi once for this process and return the settings in force."""
    global _STATE
    want = {"arch": arch, "threads": int(threads), "precision": precision}
    if _STATE is not None:
        if _STATE != want:
            raise BackendError(f"taichi already initialised in this process with {_STATE}; cannot switch to {want}")
        return _STATE
    compile_mode = os.environ.get("GKIN_COMPILE", "optimized")
    if compile_mode not in ("optimized", "fast"):
        raise BackendError(f"GKIN_COMPILE = {compile_mode!r}: must be 'optimized' (the default) or 'fast'")
    extra = {"opt_level": 0} if compile_mode == "fast" else {}
    import taichi as ti

    fp = {"f64": ti.f64, "f32": ti.f32}[precision]
    # IEEE arithmetic (fast_math off): Taichi's default lets LLVM reassociate sums and products,
    # so the bits of a trajectory changed with any edit of a kernel that kept its formulas (and
    # with the compiler's whims); without it they change only when a formula or an order of
    # summation does. Measured free here: the DEM's and contact dynamics' rates are the same
    # either way (benchmarks/log/2026-12-15_to_18.md).
    if arch == "gpu":
        found = gpu_arch()
        if found is None:
            raise BackendError("arch = 'gpu' in [backend]: no GPU backend is available on this machine (use 'cpu')")
        ti.init(arch=getattr(ti, found), default_fp=fp, log_level=ti.WARN, fast_math=False, **extra)
    elif arch == "cpu":
        ti.init(
            arch=ti.cpu, cpu_max_num_threads=int(threads), default_fp=fp, log_level=ti.WARN, fast_math=False, **extra
        )
    else:
        raise BackendError(f"arch = {arch!r} in [backend]: must be one of 'cpu', 'gpu'")
    _STATE = want
    return _STATE


_PROBE = """
import taichi as ti
ti.init(arch=ti.gpu, log_level=ti.ERROR)
print("GKIN_ARCH=" + ti.lang.impl.current_cfg().arch.name)
"""


def gpu_arch() -> str | None:
    """The GPU backend Taichi would use here ('cuda', 'vulkan', …), or None.

    Probed in a subprocess: on a machine without a GPU driver ``ti.init(arch=ti.gpu)`` can crash
    the process instead of falling back, and a failed init cannot be undone in this one.
    """
    import subprocess
    import sys

    try:
        out = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, timeout=120)
    except (subprocess.TimeoutExpired, OSError):
        return None
    for line in out.stdout.splitlines():
        if line.startswith("GKIN_ARCH="):
            name = line.split("=", 1)[1].strip()
            return name if name in ("cuda", "vulkan", "metal", "amdgpu", "opengl", "gles") else None
    return None


def current() -> dict | None:
    """The settings Taichi was initialised with in this process, or None."""
    return _STATE


def from_config(backend) -> dict:
    return init(backend.arch, backend.threads, backend.precision)
