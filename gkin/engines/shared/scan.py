"""Prefix sums for the top level of a Taichi kernel, where its loops run in parallel (a GPU's).

``prefix_sum(src, dst, m, block_sum)``: dst[i] = src[0] + … + src[i − 1] for i ≤ m (dst[m]:
the total). The blocks of SCAN_BLOCK entries sum in parallel, the blocks' sums are prefixed on
one thread (m / SCAN_BLOCK entries), then each block's entries in parallel. Integers: the same
sums, bit for bit, as one serial loop's, in any number of threads. One thread of a GPU runs
~100× slower than a CPU core, so a serial loop over 1e6 entries would cost more than a step.
``block_sum`` is the caller's scratch field: at least :func:`blocks` (m) entries.
"""

import taichi as ti

SCAN_BLOCK = 512  # entries a block


def blocks(m: int) -> int:
    """Entries of ``block_sum`` a prefix sum over up to m entries needs."""
    return m // SCAN_BLOCK + 2


@ti.func
def prefix_sum(src: ti.template(), dst: ti.template(), m, block_sum: ti.template()):
    nb = (m + SCAN_BLOCK - 1) // SCAN_BLOCK
    for b in range(nb):
        t = 0
        for i in range(b * SCAN_BLOCK, ti.min((b + 1) * SCAN_BLOCK, m)):
            t += src[i]
        block_sum[b] = t
    for _ in range(1):
        acc = 0
        for b in range(nb):
            t = block_sum[b]
            block_sum[b] = acc
            acc += t
        dst[m] = acc
    for b in range(nb):
        acc = block_sum[b]
        for i in range(b * SCAN_BLOCK, ti.min((b + 1) * SCAN_BLOCK, m)):
            dst[i] = acc
            acc += src[i]
