"""Persistent threads on a CPU: one launch for many steps.

A kernel's parallel loop over ``parts × PERSISTENT_CHUNKS`` iterations, whose first iteration of
each block of ``PERSISTENT_CHUNKS`` runs a whole thread's share of many steps (Taichi's CPU
range-for hands each thread a contiguous block of at least 512 iterations:
transforms/make_cpu_multithreaded_range_for.cpp). The threads meet at spin barriers (~0.2 µs
here) instead of a thread-pool dispatch a phase (~85 µs, and up to a few hundred µs of wake-up
in this VM). A barrier that does not complete within ``SPIN_LIMIT`` spins (~a minute: threads
that never met, e.g. more threads configured than cores) reports failure instead of hanging.
Used by the contact dynamics' threads kernel (:mod:`gkin.engines.cd.parallel`) and the DEM's
slab kernel (:mod:`gkin.engines.dem`).
"""

import taichi as ti

PERSISTENT_CHUNKS = 512  # iterations a thread in the persistent loop
SPIN_LIMIT = 4_000_000_000  # spins of one barrier before it is declared failed (~a minute)


@ti.func
def spin_barrier(
    bar: ti.template(), parts: ti.template(), gen, error: ti.template(), slot: ti.template(), code: ti.template()
):
    """Wait until all ``parts`` threads have arrived at their gen-th barrier of this launch
    (``bar[0]`` zeroed at the launch's start); returns gen + 1. On a timeout ``error[slot]`` is
    set to ``code`` (the owner's error state) and the thread goes on."""
    ti.atomic_add(bar[0], 1)
    target = (gen + 1) * parts
    spins = ti.cast(0, ti.i64)
    while ti.atomic_add(bar[0], 0) < target:
        spins += 1
        if spins > ti.i64(SPIN_LIMIT):
            error[slot] = code
            break
    return gen + 1
