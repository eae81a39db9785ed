"""Broad phase: a cell list and a Verlet pair list that carries the contact history.

Assumptions
- Pairs are a *half* list: pair (i, j) with j > i is stored once, in the segment of i
  (CSR layout: ``start[i] .. start[i+1]`` index ``j``). A pair enters the list when
  |x_i − x_j| < R_i + R_j + skin.
- The list is rebuilt when some grain has moved more than skin/2 since the last build (the
  owner sets the rebuild flag), so no contact is missed in between.
- The contact history of a pair (the shear spring ``fs``, the ``BONDED`` and ``ACTIVE`` flags;
  ``fs`` is non-zero only on a pair flagged ``ACTIVE``) survives a rebuild: each new pair looks itself up in the old segment of i (a few entries). A bonded pair
  stays in the list whatever its distance (a bond is unbreakable).
- An owner may ask for ``history`` more floats per pair (``hist``, a vector per pair: the
  contact-dynamics engine keeps the impulses of each contact point there for the warm start);
  they are carried over a rebuild like ``fs``.
- Cells have a side of at least 2 R_max + skin and cover a fixed region; grains outside it are
  clamped to the border cells, which stays correct (clamping never separates neighbours), only
  slower.
- Sorted lists (``sort=True``, the DEM): at every rebuild the grains are re-ordered along the
  cells (row-major cells, and within a cell by grain id), so a grain's neighbours sit near it in
  memory. The order is a function of the positions alone, so a restart from a frame rebuilds
  exactly the run's order. The owner moves its per-grain fields (``order``: new slot → old slot)
  and maps ids at its interface (``gid``: slot → id, ``slot``: id → slot).
- ``owners=True`` (the DEM's serial pass): each listed pair also stores its first grain
  (``owner``), for a flat loop over the pairs of a block of grains.
- Every loop works both inside a serialized many-step kernel and at the top level of a kernel
  (parallel); the order is the same in both (the cell fill is one serial loop), so the list, and
  the forces summed over it, do not depend on the number of threads.
- ``parallel=True`` (a GPU's kernels): no loop over the grains or the cells runs on one thread.
  The cell fill places each grain at an atomically counted place, then sorts each cell by grain
  id (a short insertion sort a cell, in parallel); the prefix sums are blocked
  (gkin.engines.shared.scan: the blocks' sums in parallel, their prefix serial over n / 512 entries);
  the serial passes that carry bonds beyond the cut run only when a parallel search found one.
  The list is the serial build's, entry for entry (tests/engines/test_broadphase.py), at about
  (cells + 2 n) / 512 steps on one thread a rebuild instead of ~5 n + cells + 2 pairs (one
  thread of a GPU is of the order of 100× slower than a CPU core).
"""

import math

import taichi as ti

from gkin.engines.shared.scan import blocks, prefix_sum

ACTIVE = 1  # touching (or bonded) at the last force evaluation
SLIDING = 2  # at the Coulomb limit at the last force evaluation
BONDED = 4  # an unbreakable normal + shear bond

# integer state slots
N_PAIRS, OVERFLOW, REBUILDS, BONDS_BEYOND = 0, 1, 2, 3  # BONDS_BEYOND: set by the parallel build only


def pair_capacity_per_grain(r_min: float, r_max: float, skin: float) -> int:
    """Upper bound on the neighbours of one grain: how many disks of radius r_min fit in the
    annulus R_max < r < R_max + 2 r_min + skin (area ratio), plus a margin."""
    outer = r_max + 2.0 * r_min + skin
    return int(math.ceil((outer**2 - r_max**2) / r_min**2)) + 4


@ti.data_oriented
class NeighbourList:
    def __init__(
        self,
        n: int,
        r_min: float,
        r_max: float,
        skin: float,
        region,
        fb: ti.FieldsBuilder,
        history: int = 0,
        sort: bool = False,
        reverse: bool = False,
        owners: bool = False,
        parallel: bool = False,
    ):
        """``region`` = (x0, y0, x1, y1): the part of the plane the cells cover. ``sort``: the
        owner's grains are re-ordered along the cells at every rebuild; ``parallel``: the rebuild
        for kernels whose top-level loops run on a GPU (module docstring)."""
        self.n = n
        self.parallel = bool(parallel)
        self.sort = bool(sort)
        self.reverse = bool(reverse)
        self.owners = bool(owners)
        self.history = int(history)
        self.skin = float(skin)
        self.h = 2.0 * r_max + skin
        x0, y0, x1, y1 = region
        self.ox, self.oy = float(x0), float(y0)
        self.ncx = max(1, int(math.ceil((x1 - x0) / self.h)))
        self.ncy = max(1, int(math.ceil((y1 - y0) / self.h)))
        self.ncell = self.ncx * self.ncy
        self.cap = n * pair_capacity_per_grain(r_min, r_max, skin)

        self.cell_start = ti.field(ti.i32)
        self.cell_cursor = ti.field(ti.i32)
        fb.dense(ti.i, self.ncell + 1).place(self.cell_start, self.cell_cursor)
        self.cell_items = ti.field(ti.i32)
        self.grain_cell = ti.field(ti.i32)
        self.count = ti.field(ti.i32)
        fb.dense(ti.i, n).place(self.cell_items, self.grain_cell, self.count)
        self.x_ref = ti.Vector.field(2, float)
        fb.dense(ti.i, n).place(self.x_ref)
        self.start = ti.field(ti.i32)
        self.old_start = ti.field(ti.i32)
        fb.dense(ti.i, n + 1).place(self.start, self.old_start)
        self.j = ti.field(ti.i32)
        self.flags = ti.field(ti.i32)
        self.fs = ti.field(float)
        self.old_j = ti.field(ti.i32)
        self.old_flags = ti.field(ti.i32)
        self.old_fs = ti.field(float)
        fb.dense(ti.i, self.cap).place(self.j, self.flags, self.fs)  # read every step
        fb.dense(ti.i, self.cap).place(self.old_j, self.old_flags, self.old_fs)  # only at rebuilds
        if self.owners:  # each pair's first grain (for a flat loop over pairs)
            self.owner = ti.field(ti.i32)
            fb.dense(ti.i, self.cap).place(self.owner)
        if self.history:
            self.hist = ti.Vector.field(self.history, float)
            self.old_hist = ti.Vector.field(self.history, float)
            fb.dense(ti.i, self.cap).place(self.hist)
            fb.dense(ti.i, self.cap).place(self.old_hist)
        self.state = ti.field(ti.i32)
        fb.dense(ti.i, 4).place(self.state)
        if self.parallel:
            self.block_sum = ti.field(ti.i32)
            fb.dense(ti.i, blocks(max(self.ncell, n) + 1)).place(self.block_sum)
        if self.sort:
            self.gid = ti.field(ti.i32)  # slot → grain id
            self.slot = ti.field(ti.i32)  # grain id → slot
            self.order = ti.field(ti.i32)  # at the last rebuild: new slot → old slot
            self.rank = ti.field(ti.i32)  # at the last rebuild: old slot → new slot
            self.scratch_i = ti.field(ti.i32)
            fb.dense(ti.i, n).place(self.gid, self.slot, self.order, self.rank, self.scratch_i)
        if self.reverse:
            self.rev_start = ti.field(ti.i32)  # pairs (i, j) by j: rev_k[rev_start[j] .. rev_start[j+1]]
            fb.dense(ti.i, n + 1).place(self.rev_start)
            self.rev_k = ti.field(ti.i32)
            fb.dense(ti.i, self.cap).place(self.rev_k)

    # ------------------------------------------------------------------ helpers
    @ti.func
    def cell_xy(self, p):
        cx = ti.min(ti.max(ti.cast(ti.floor((p[0] - self.ox) / self.h), ti.i32), 0), self.ncx - 1)
        cy = ti.min(ti.max(ti.cast(ti.floor((p[1] - self.oy) / self.h), ti.i32), 0), self.ncy - 1)
        return cx, cy

    @ti.func
    def find(self, i, j):
        """Index of pair (i, j), j > i, in the current list, or -1."""
        found = -1
        for k in range(self.start[i], self.start[i + 1]):
            if self.j[k] == j:
                found = k
        return found

    # ------------------------------------------------------------------ rebuild
    @ti.func
    def old_slot(self, i):
        """The slot grain i (a slot of the new order) had when the old list was built."""
        out = i
        if ti.static(self.sort):
            out = self.order[i]
        return out

    @ti.func
    def new_slot(self, o):
        """The slot now of the grain that was in slot o when the old list was built."""
        out = o
        if ti.static(self.sort):
            out = self.rank[o]
        return out

    @ti.func
    def keep_old(self):
        """Keep the current list for the history transfer."""
        for i in range(self.n + 1):
            self.old_start[i] = self.start[i]
        for k in range(self.state[N_PAIRS]):
            self.old_j[k] = self.j[k]
            self.old_flags[k] = self.flags[k]
            self.old_fs[k] = self.fs[k]
            if ti.static(self.history > 0):
                self.old_hist[k] = self.hist[k]

    @ti.func
    def bin(self, x):
        """Cell list by counting sort: cell-major, and within a cell in the order of the grains'
        ids (``gid``), so the order is a function of the positions alone, whatever the slots'
        order before (the fill is one serial loop: deterministic on any number of threads)."""
        for c in range(self.ncell + 1):
            self.cell_cursor[c] = 0
        for i in range(self.n):
            cx, cy = self.cell_xy(x[i])
            c = cy * self.ncx + cx
            self.grain_cell[i] = c
            ti.atomic_add(self.cell_cursor[c], 1)
        if ti.static(not self.parallel):
            for _ in range(1):
                acc = 0
                for c in range(self.ncell):
                    cnt = self.cell_cursor[c]
                    self.cell_start[c] = acc
                    self.cell_cursor[c] = acc
                    acc += cnt
                self.cell_start[self.ncell] = acc
                for g in range(self.n):
                    i = g
                    if ti.static(self.sort):
                        i = self.slot[g]
                    c = self.grain_cell[i]
                    self.cell_items[self.cell_cursor[c]] = i
                    self.cell_cursor[c] += 1
        else:
            prefix_sum(self.cell_cursor, self.cell_start, self.ncell, self.block_sum)
            for c in range(self.ncell):
                self.cell_cursor[c] = self.cell_start[c]
            for i in range(self.n):
                self.cell_items[ti.atomic_add(self.cell_cursor[self.grain_cell[i]], 1)] = i
            for c in range(self.ncell):  # the serial fill's order: by grain id within a cell
                self.sort_segment(self.cell_items, self.cell_start[c], self.cell_start[c + 1], True)

    @ti.func
    def sort_key(self, item, by_grain_id: ti.template()):
        """An item's key in :meth:`sort_segment`: itself, or (``by_grain_id``) the id of the grain
        in slot ``item`` (the order of the serial cell fill within a cell)."""
        out = item
        if ti.static(by_grain_id and self.sort):
            out = self.gid[item]
        return out

    @ti.func
    def sort_segment(self, items: ti.template(), lo, hi, by_grain_id: ti.template()):
        """Insertion sort of the (short) segment items[lo:hi] by :meth:`sort_key` (unique keys:
        one order, whatever order the segment was filled in)."""
        for a in range(lo + 1, hi):
            item = items[a]
            key = self.sort_key(item, by_grain_id)
            b = a - 1
            while b >= lo:
                if self.sort_key(items[b], by_grain_id) > key:
                    items[b + 1] = items[b]
                    b -= 1
                else:
                    break
            items[b + 1] = item

    @ti.func
    def take_order(self):
        """Sorted lists (``sort``): the cell order becomes the grains' slot order. The owner
        permutes its per-grain fields by ``order`` (new slot → old slot) right after."""
        for s in range(self.n):
            o = self.cell_items[s]
            self.order[s] = o
            self.rank[o] = s
            self.scratch_i[s] = self.gid[o]
        for s in range(self.n):
            self.gid[s] = self.scratch_i[s]
            self.slot[self.scratch_i[s]] = s
            self.scratch_i[s] = self.grain_cell[self.order[s]]
        for s in range(self.n):
            self.grain_cell[s] = self.scratch_i[s]
            self.cell_items[s] = s

    @ti.func
    def _bonded_beyond(self, x, radius, o, q):
        """Old entry q (of old slot o) is a bond that the distance search will not find."""
        out = 0
        if self.old_flags[q] & BONDED:
            a, b = self.new_slot(o), self.new_slot(self.old_j[q])
            d = x[a] - x[b]
            cut = radius[a] + radius[b] + self.skin
            if d.dot(d) >= cut * cut:
                out = 1
        return out

    @ti.func
    def _take_history(self, k, oi, oj):
        """New pair k (old slots oi, oj) takes its history from the old list, if it was there."""
        self.fs[k] = 0.0
        self.flags[k] = 0
        if ti.static(self.history > 0):
            self.hist[k] = ti.Vector.zero(float, self.history)
        lo, hi = ti.min(oi, oj), ti.max(oi, oj)
        for q in range(self.old_start[lo], self.old_start[lo + 1]):
            if self.old_j[q] == hi:
                self.fs[k] = self.old_fs[q]
                if ti.static(self.history > 0):
                    self.hist[k] = self.old_hist[q]
                # invariant used by the step: fs != 0 ⇒ flags != 0
                self.flags[k] = self.old_flags[q] & (BONDED | ACTIVE)

    @ti.func
    def _scan(self, x, radius, i, fill: ti.template()):
        """Grain i's pairs (j > i, within the cut) from the cell list: counted, or (``fill``)
        written from ``start[i]`` with their history. Returns how many."""
        cnt = 0
        oi = self.old_slot(i)
        cx, cy = self.cell_xy(x[i])
        for dy in ti.static(range(-1, 2)):
            for dx in ti.static(range(-1, 2)):
                ax, ay = cx + dx, cy + dy
                if 0 <= ax < self.ncx and 0 <= ay < self.ncy:
                    c = ay * self.ncx + ax
                    for s in range(self.cell_start[c], self.cell_start[c + 1]):
                        jj = self.cell_items[s]
                        if jj > i:
                            d = x[i] - x[jj]
                            cut = radius[i] + radius[jj] + self.skin
                            if d.dot(d) < cut * cut:
                                if ti.static(fill):
                                    k = self.start[i] + cnt
                                    self.j[k] = jj
                                    if ti.static(self.owners):
                                        self.owner[k] = i
                                    self._take_history(k, oi, self.old_slot(jj))
                                cnt += 1
        return cnt

    @ti.func
    def build(self, x, radius):
        """Pairs from the cell list, each new pair taking its history from the old list (looked
        up in the old segment of whichever of the two had the lower old slot: the shear spring
        of a pair does not depend on which grain is first); bonds beyond the cut carried over."""
        n = self.n
        # 1. count the pairs of each grain (bonds beyond the cut: a serial pass, they are rare)
        for i in range(n):
            self.count[i] = self._scan(x, radius, i, False)
        if ti.static(not self.parallel):
            for _ in range(1):
                self._count_bonds_beyond(x, radius)
                acc = 0
                for i in range(n):
                    self.start[i] = acc
                    acc += self.count[i]
                self.start[n] = acc
                self._close_count(acc)
        else:  # the bonds' serial passes only where a parallel search found a bond beyond the cut
            self.state[BONDS_BEYOND] = 0
            for o in range(n):
                for q in range(self.old_start[o], self.old_start[o + 1]):
                    if self._bonded_beyond(x, radius, o, q):
                        self.state[BONDS_BEYOND] = 1
            for _ in range(1):
                if self.state[BONDS_BEYOND] != 0:
                    self._count_bonds_beyond(x, radius)
            prefix_sum(self.count, self.start, n, self.block_sum)
            for _ in range(1):
                self._close_count(self.start[n])
        # 2. fill, carrying the history over
        for i in range(n):
            if self.state[OVERFLOW] == 0:
                self.count[i] = self.start[i] + self._scan(x, radius, i, True)  # where the bonds beyond the cut go
            self.x_ref[i] = x[i]
        if ti.static(not self.parallel):
            for _ in range(1):
                if self.state[OVERFLOW] == 0:
                    self._fill_bonds_beyond(x, radius)
        else:
            for _ in range(1):
                if self.state[OVERFLOW] == 0 and self.state[BONDS_BEYOND] != 0:
                    self._fill_bonds_beyond(x, radius)
        if ti.static(self.reverse):
            self.build_reverse()

    @ti.func
    def _count_bonds_beyond(self, x, radius):
        """(One thread) each bond beyond the cut counted with its lower new slot."""
        for o in range(self.n):
            for q in range(self.old_start[o], self.old_start[o + 1]):
                if self._bonded_beyond(x, radius, o, q):
                    self.count[ti.min(self.new_slot(o), self.new_slot(self.old_j[q]))] += 1

    @ti.func
    def _close_count(self, acc):
        """(One thread) the list's size from the counts' total ``acc``, or an overflow (no pairs)."""
        if acc > self.cap:
            self.state[OVERFLOW] = 1
            acc = 0
            for i in range(self.n + 1):
                self.start[i] = 0
        self.state[N_PAIRS] = acc
        self.state[REBUILDS] += 1

    @ti.func
    def _fill_bonds_beyond(self, x, radius):
        """(One thread) each bond beyond the cut appended to its lower new slot's pairs."""
        for o in range(self.n):
            for q in range(self.old_start[o], self.old_start[o + 1]):
                if self._bonded_beyond(x, radius, o, q):
                    a, b = self.new_slot(o), self.new_slot(self.old_j[q])
                    lo = ti.min(a, b)
                    k = self.count[lo]
                    self.j[k] = ti.max(a, b)
                    if ti.static(self.owners):
                        self.owner[k] = lo
                    self.fs[k] = self.old_fs[q]
                    self.flags[k] = BONDED
                    if ti.static(self.history > 0):
                        self.hist[k] = self.old_hist[q]
                    self.count[lo] = k + 1

    @ti.func
    def build_reverse(self):
        """The list by second grain (``reverse``): for grain j, the indices k of its pairs (i, j),
        i < j, in increasing k (so in increasing i), whatever the threads' interleaving: a gather
        over them sums in the serial kernel's order."""
        n = self.n
        for i in range(n):
            self.count[i] = 0
        for i in range(n):
            for k in range(self.start[i], self.start[i + 1]):
                ti.atomic_add(self.count[self.j[k]], 1)
        if ti.static(not self.parallel):
            for _ in range(1):
                acc = 0
                for i in range(n):
                    self.rev_start[i] = acc
                    acc += self.count[i]
                    self.count[i] = self.rev_start[i]
                self.rev_start[n] = acc
        else:
            prefix_sum(self.count, self.rev_start, n, self.block_sum)
            for i in range(n):
                self.count[i] = self.rev_start[i]
        for i in range(n):
            for k in range(self.start[i], self.start[i + 1]):
                self.rev_k[ti.atomic_add(self.count[self.j[k]], 1)] = k
        for j in range(n):  # each (short) segment in increasing k
            self.sort_segment(self.rev_k, self.rev_start[j], self.rev_start[j + 1], False)

    @ti.func
    def rebuild(self, x, radius):
        """The whole rebuild of an unsorted list (the owner's slots never move)."""
        self.keep_old()
        self.bin(x)
        self.build(x, radius)
