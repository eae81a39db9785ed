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
- Every loop works both inside a serialized many-step kernel (deterministic order) and at the top
  level of a kernel (parallel; the cell fill order, hence force summation order, then varies).
"""


import math

import taichi as ti

ACTIVE = 1  # touching (or bonded) at the last force evaluation
SLIDING = 2  # at the Coulomb limit at the last force evaluation
BONDED = 4  # an unbreakable normal + shear bond

# integer state slots
N_PAIRS, OVERFLOW, REBUILDS = 0, 1, 2


def pair_capacity_per_grain(r_min: float, r_max: float, skin: float) -> int:
    """Upper bound on the neighbours of one grain: how many disks of radius r_min fit in the
    annulus R_max < r < R_max + 2 r_min + skin (area ratio), plus a margin."""
    outer = r_max + 2.0 * r_min + skin
    return int(math.ceil((outer**2 - r_max**2) / r_min**2)) + 4


@ti.data_oriented
class NeighbourList:
    def __init__(self, n: int, r_min: float, r_max: float, skin: float, region, fb: ti.FieldsBuilder,
                 history: int = 0):
        """``region`` = (x0, y0, x1, y1): the part of the plane the cells cover."""
        self.n = n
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
        if self.history:
            self.hist = ti.Vector.field(self.history, float)
            self.old_hist = ti.Vector.field(self.history, float)
            fb.dense(ti.i, self.cap).place(self.hist)
            fb.dense(ti.i, self.cap).place(self.old_hist)
        self.state = ti.field(ti.i32)
        fb.dense(ti.i, 4).place(self.state)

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

    @ti.func
    def _old_bonded_beyond(self, x, radius, i, k):
        """Old entry k of grain i is a bond that the distance search will not find."""
        out = 0
        if self.old_flags[k] & BONDED:
            jj = self.old_j[k]
            d = x[i] - x[jj]
            cut = radius[i] + radius[jj] + self.skin
            if d.dot(d) >= cut * cut:
                out = 1
        return out

    # ------------------------------------------------------------------ rebuild
    @ti.func
    def rebuild(self, x, radius):
        n = self.n
        # 1. keep the old list for the history transfer
        for i in range(n + 1):
            self.old_start[i] = self.start[i]
        for k in range(self.state[N_PAIRS]):
            self.old_j[k] = self.j[k]
            self.old_flags[k] = self.flags[k]
            self.old_fs[k] = self.fs[k]
            if ti.static(self.history > 0):
                self.old_hist[k] = self.hist[k]
        # 2. cell list (counting sort)
        for c in range(self.ncell + 1):
            self.cell_cursor[c] = 0
        for i in range(n):
            cx, cy = self.cell_xy(x[i])
            c = cy * self.ncx + cx
            self.grain_cell[i] = c
            ti.atomic_add(self.cell_cursor[c], 1)
        for _ in range(1):
            acc = 0
            for c in range(self.ncell):
                cnt = self.cell_cursor[c]
                self.cell_start[c] = acc
                self.cell_cursor[c] = acc
                acc += cnt
            self.cell_start[self.ncell] = acc
        for i in range(n):
            slot = ti.atomic_add(self.cell_cursor[self.grain_cell[i]], 1)
            self.cell_items[slot] = i
        # 3. count the pairs of each grain
        for i in range(n):
            cnt = 0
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
                                    cnt += 1
            for k in range(self.old_start[i], self.old_start[i + 1]):
                cnt += self._old_bonded_beyond(x, radius, i, k)
            self.count[i] = cnt
        for _ in range(1):
            acc = 0
            for i in range(n):
                self.start[i] = acc
                acc += self.count[i]
            self.start[n] = acc
            if acc > self.cap:
                self.state[OVERFLOW] = 1
                acc = 0
                for i in range(n + 1):
                    self.start[i] = 0
            self.state[N_PAIRS] = acc
            self.state[REBUILDS] += 1
        # 4. fill, carrying the history over
        for i in range(n):
            if self.state[OVERFLOW] == 0:
                k = self.start[i]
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
                                        self.j[k] = jj
                                        self.fs[k] = 0.0
                                        self.flags[k] = 0
                                        if ti.static(self.history > 0):
                                            self.hist[k] = ti.Vector.zero(float, self.history)
                                        for q in range(self.old_start[i], self.old_start[i + 1]):
                                            if self.old_j[q] == jj:
                                                self.fs[k] = self.old_fs[q]
                                                if ti.static(self.history > 0):
                                                    self.hist[k] = self.old_hist[q]
                                                # invariant used by the step: fs != 0 ⇒ flags != 0
                                                self.flags[k] = self.old_flags[q] & (BONDED | ACTIVE)
                                        k += 1
                for q in range(self.old_start[i], self.old_start[i + 1]):
                    if self._old_bonded_beyond(x, radius, i, q):
                        self.j[k] = self.old_j[q]
                        self.fs[k] = self.old_fs[q]
                        self.flags[k] = BONDED
                        if ti.static(self.history > 0):
                            self.hist[k] = self.old_hist[q]
                        k += 1
            self.x_ref[i] = x[i]
