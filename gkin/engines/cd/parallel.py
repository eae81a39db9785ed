"""Contact dynamics' parallel solver: Gauss–Seidel across colours, parallel within a colour.

Partition (every step, after detection; O(N + contacts)):

- The grains' bounding box at the middle configuration is cut into nx × ny *blocks*; a grain's
  block is (bx, by). A grain–grain contact whose two grains' blocks differ by at most one in each
  direction goes to the *lane* of block (min bx, min by): its grains lie in that block or in the
  next one right, up, or up-right. Every other contact goes to the *serial lane*: a wall's (a
  wall is one body touched all along the sample) and a bonded pair farther apart than a block.
- Lane (bx, by) has the colour (bx mod 2, by mod 2). Two lanes of one colour are two blocks or
  more apart in x or in y, so the grains their contacts touch are disjoint: the lanes of a colour
  can be swept at the same time, by different threads, with no write shared.
- A sweep: the four colours in turn (Gauss–Seidel across colours), the lanes of a colour in
  parallel, each lane a Gauss–Seidel sweep of its contacts in order (:meth:`NLGS.local_solve`,
  the lane's own active set between full sweeps, as in :mod:`gkin.engines.cd.nlgs`), then the
  serial lane. This is non-linear Gauss–Seidel in another order, lane by lane: the solution meets
  the same criterion (the "Quad" norm over every candidate, checked on full sweeps) but the
  iterates are not the serial kernel's, nor (for a frictional, hyperstatic packing, where the
  impulses are not unique) always its impulses; the velocities of a frictionless step are unique
  and agree within the tolerance (tested).

Kernels (:meth:`gkin.engines.cd.ContactDynamics.kernel_for`):

- ``threads`` (P CPU threads): bands across the sample's longer side, 2 × 4 × P of them (fewer
  where a band would be thinner than a contact's reach), so each colour holds four lanes a
  thread. One launch runs many steps: P *persistent* threads (one parallel loop of P × 512
  iterations, of which the first of each 512 works: Taichi's CPU range-for gives each thread at
  least 512 contiguous iterations) meet at spin barriers (a shared counter: ~0.2 µs a barrier
  here, where one parallel loop's dispatch costs ~85 µs and a sweep of 2e4 grains ~0.5 ms).
  Thread 0 alone checks the list and moves the walls; the rest is shared out: the bodies'
  prediction and update by ranges of bodies; the detection by ranges of grains, each thread into
  its own region of the contact list, the regions then moved together in thread order (so the
  list, and the run, do not depend on the threads' timing); the partition's counting sort by
  ranges of contacts; the warm start and the sweeps by lanes; the walls' forces and the
  diagnostics as per-thread parts added in thread order. The grains' ids must follow space for a
  band to be a contiguous range of the arrays (the preparation numbers them so): with ids at
  random the threads write to the same cache lines and two threads ran slower than one
  (measured: 0.83× of one thread at 2e4 disks, 100 sweeps a step; 1.67× with the preparation's
  numbering; benchmarks/log/2026-12-15_to_18.md). A barrier
  that waits more than ~a minute (threads that never met) is an engine error, not a hang.
- ``colours`` (a GPU): blocks about one contact reach across (2 r_max + alert), so thousands of
  lanes a colour; every phase is a launch of parallel loops: the rebuild check, the prediction
  (the walls' motion on one thread), the detection (each contact at an atomically counted place
  of the list), the partition (lanes counted and filled with atomics, their starts a blocked
  prefix sum over the lanes, gkin.engines.shared.scan), the warm start and each sweep (a parallel
  loop a colour over its lanes, the serial lane one lane of its own), the update (the walls'
  forces and the diagnostics summed with atomics); the host launches the sweeps and reads the residual every ``check_every``.
  The contacts' order, and so the iterates, then depend on the threads' timing.
"""

import taichi as ti

from gkin.engines.cd.parameters import ALTERNATING, ATOMIC, BACKWARD, DIAG, ERR_THREADS, IST, PER_THREAD, PRM, SHUFFLED
from gkin.engines.shared.scan import blocks, prefix_sum
from gkin.engines.shared.spin import PERSISTENT_CHUNKS, spin_barrier

BANDS_A_THREAD = 4  # the threads kernel's bands: 2 colours × this × threads (thinner: fewer)


class ParallelNLGS:
    """Mixin of :class:`gkin.engines.cd.ContactDynamics`: the partition into lanes and the
    parallel sweeps (fields made by :meth:`_lane_fields` for the ``threads`` and ``colours``
    kernels only)."""

    def _lane_fields(self, fb) -> None:
        n, cap = self.n, self.cap
        self.max_lanes = 2 * BANDS_A_THREAD * self.parts if self.kernel == "threads" else n + 1
        self.g_bx = ti.field(ti.i32)  # each grain's block
        self.g_by = ti.field(ti.i32)
        fb.dense(ti.i, n).place(self.g_bx, self.g_by)
        self.c_lane = ti.field(ti.i32)
        self.c_order = ti.field(ti.i32)  # the step's contacts, lane by lane
        fb.dense(ti.i, cap).place(self.c_lane, self.c_order)
        self.lane_start = ti.field(ti.i32)  # lanes' segments of c_order (the serial lane last)
        fb.dense(ti.i, self.max_lanes + 2).place(self.lane_start)
        self.lane_fill = ti.field(ti.i32)
        self.lane_nact = ti.field(ti.i32)  # each lane's active contacts, c_active[lane_start:]
        fb.dense(ti.i, self.max_lanes + 1).place(self.lane_fill, self.lane_nact)
        if self.kernel == "colours":  # the lanes' prefix sum's blocks (gkin.engines.shared.scan)
            self.lane_block_sum = ti.field(ti.i32)
            fb.dense(ti.i, blocks(self.max_lanes + 1)).place(self.lane_block_sum)
        self.bar = ti.field(ti.i64)  # the persistent threads' barrier counter
        fb.dense(ti.i, 1).place(self.bar)
        self.part = ti.Vector.field(2, float)  # per thread (Σ|Δr|², Σ|r|²) of a sweep, by parity
        fb.dense(ti.ij, (2, max(self.parts, 1))).place(self.part)
        self.sweep_sums = ti.field(float)  # the colours kernel's sums of a sweep
        fb.dense(ti.i, 2).place(self.sweep_sums)
        self.bbox = ti.Vector.field(4, float)  # the colours kernel's bounding box of the grains
        fb.dense(ti.i, 1).place(self.bbox)
        if self.kernel == "threads":
            P, L = self.parts, self.max_lanes + 1
            self.region_count = ti.field(ti.i32)  # contacts each thread detected (in its region)
            self.bpart = ti.Vector.field(4, float)  # each thread's grains' bounding box
            fb.dense(ti.i, P).place(self.region_count, self.bpart)
            self.lcount = ti.field(ti.i32)  # contacts of each (thread, lane), then where they go
            fb.dense(ti.ij, (P, L)).place(self.lcount)
            self.fpart = ti.Vector.field(3, float)  # per thread and wall: force, its window sum, contacts
            fb.dense(ti.ij, (P, 4)).place(self.fpart)
            self.dpart = ti.field(float)  # per thread: the diagnostics' sums
            fb.dense(ti.ij, (P, DIAG.size)).place(self.dpart)

    # ------------------------------------------------------------------ partition
    @ti.func
    def colour_lanes(self, g):
        """Phase g of a sweep: colour g = (g mod 2, g // 2) of the blocks for g < 4, the serial
        lane for g = 4. Returns (lanes in x of that colour, lanes in all)."""
        nx, ny = ti.cast(self.ist[IST.NX], ti.i32), ti.cast(self.ist[IST.NY], ti.i32)
        cx = (nx - g % 2 + 1) // 2
        cy = (ny - g // 2 + 1) // 2
        cnt = cx * cy
        if g == 4:
            cx, cnt = 1, 1
        return cx, cnt

    @ti.func
    def lane_of(self, g, k, cx):
        """The k-th lane of phase g."""
        nx = ti.cast(self.ist[IST.NX], ti.i32)
        lane = g % 2 + 2 * (k % cx) + nx * (g // 2 + 2 * (k // cx))
        if g == 4:
            lane = nx * ti.cast(self.ist[IST.NY], ti.i32)
        return lane

    # ------------------------------------------------------------------ one lane
    @ti.func
    def sweep_lane(self, lane, full, it):
        """One Gauss–Seidel sweep of a lane (every contact on a full sweep, else its active
        ones), in the configured order; after a full sweep the lane's active set is renewed.
        Returns the lane's Σ|Δr|², Σ|r|² on a full sweep (0, 0 on the others, never checked)."""
        base = self.lane_start[lane]
        size = self.lane_start[lane + 1] - base
        na = size
        if not full:
            na = self.lane_nact[lane]
        order = self.ist[IST.ORDER]
        stride = 1
        if order == SHUFFLED:
            stride = self.coprime_stride(na)
        backward = order == BACKWARD or (order == ALTERNATING and it % 2 == 1)
        sd, sr = 0.0, 0.0
        if full:  # only full sweeps are checked: the sweeps between do not sum (as in nlgs.py)
            for s in range(na):
                d2, r2 = self.local_solve(
                    self.c_order[base + self.sweep_position(s, na, stride, backward, order == SHUFFLED)]
                )
                sd += d2
                sr += r2
        else:
            for s in range(na):
                self.local_solve(self.c_active[base + self.sweep_position(s, na, stride, backward, order == SHUFFLED)])
        if full:
            k = 0
            for s in range(size):
                c = self.c_order[base + s]
                if self.c_rn[c] != 0.0 or self.c_flag[c] != 0:
                    self.c_active[base + k] = c
                    k += 1
            self.lane_nact[lane] = k
        return sd, sr

    @ti.func
    def is_full(self, it):
        check = ti.cast(self.ist[IST.CHECK], ti.i32)
        return it == 0 or (it + 1) % check == 0 or it + 1 >= ti.cast(self.ist[IST.MAXIT], ti.i32)

    # ------------------------------------------------------------------ persistent threads
    @ti.func
    def barrier(self, gen):
        """Wait until every thread has arrived here (the gen-th barrier of this launch)."""
        return spin_barrier(self.bar, self.parts, gen, self.ist, IST.ERROR, ERR_THREADS)

    @ti.func
    def solve_threads(self, p, gen):
        """Thread p's part of the sweeps to the tolerance; returns the barrier count."""
        m = ti.cast(self.ist[IST.NC], ti.i32)
        maxit = ti.cast(self.ist[IST.MAXIT], ti.i32)
        check = ti.cast(self.ist[IST.CHECK], ti.i32)
        tol = self.prm[PRM.TOL]
        it = 0
        res = 0.0
        done = m == 0
        while not done:
            full = self.is_full(it)
            sd, sr = 0.0, 0.0
            for g in range(5):  # the colours, then the serial lane (thread 0's: one lane)
                cx, cnt = self.colour_lanes(g)
                k = p
                while k < cnt:
                    d2, r2 = self.sweep_lane(self.lane_of(g, k, cx), full, it)
                    sd += d2
                    sr += r2
                    k += self.parts
                if g < 4 and cnt > 0:
                    gen = self.barrier(gen)
            self.part[it % 2, p] = ti.Vector([sd, sr])
            gen = self.barrier(gen)
            it += 1
            if it % check == 0 or it >= maxit:
                td, tr = 0.0, 0.0
                for q in ti.static(range(self.parts)):  # every thread adds them in one order
                    td += self.part[(it - 1) % 2, q][0]
                    tr += self.part[(it - 1) % 2, q][1]
                res = 0.0
                if tr > 0.0:
                    res = ti.sqrt(td / tr)
                if res < tol or it >= maxit:
                    done = True
            if self.ist[IST.ERROR] == ERR_THREADS:
                done = True
        if p == 0:
            self.record_solve(it, res)
        return gen

    @ti.func
    def share(self, p, m):
        """Thread p's share lo … hi − 1 of m items (0 … m − 1, in order)."""
        return p * m // self.parts, (p + 1) * m // self.parts

    @ti.func
    def contact_share(self, p, m):
        """Thread p's share of the step's m contacts, never splitting a pair's two points or a
        grain's points on one wall (their slots share an entry of the history)."""
        lo, hi = self.share(p, m)
        lo = self.next_owner(lo, m)
        hi = self.next_owner(hi, m)
        return lo, hi

    @ti.func
    def next_owner(self, c, m):
        """The first contact at or after c whose slot's owner differs from contact c − 1's."""
        k = c
        while 0 < k < m and self.c_src[k] // 2 == self.c_src[k - 1] // 2:
            k += 1
        return k

    @ti.func
    def move_contact(self, dst, src):
        self.c_a[dst], self.c_b[dst], self.c_n[dst] = self.c_a[src], self.c_b[src], self.c_n[src]
        self.c_ca[dst], self.c_cb[dst], self.c_umin[dst] = self.c_ca[src], self.c_cb[src], self.c_umin[src]
        self.c_mu[dst], self.c_wnn[dst], self.c_wnt[dst] = self.c_mu[src], self.c_wnn[src], self.c_wnt[src]
        self.c_wtt[dst], self.c_idet[dst], self.c_rn[dst] = self.c_wtt[src], self.c_idet[src], self.c_rn[src]
        self.c_rt[dst], self.c_flag[dst], self.c_src[dst] = self.c_rt[src], self.c_flag[src], self.c_src[src]
        self.c_p[dst], self.c_g[dst] = self.c_p[src], self.c_g[src]

    @ti.func
    def blocks(self, lo, hi):
        """Blocks (nx, ny) of the bounding box lo–hi, the threads kernel's bands (module docstring)."""
        ext = ti.max(hi - lo, 1e-300)
        reach = self.prm[PRM.REACH]
        nx, ny = 1, 1
        if ext[1] >= ext[0]:
            ny = ti.max(1, ti.min(ti.cast(ext[1] / reach, ti.i32), self.max_lanes))
        else:
            nx = ti.max(1, ti.min(ti.cast(ext[0] / reach, ti.i32), self.max_lanes))
        return nx, ny

    @ti.func
    def contact_lane(self, c, nx, serial):
        a, b = self.c_a[c], self.c_b[c]
        lane = serial
        if b < self.n:
            bxa, bya, bxb, byb = self.g_bx[a], self.g_by[a], self.g_bx[b], self.g_by[b]
            if ti.abs(bxa - bxb) <= 1 and ti.abs(bya - byb) <= 1:
                lane = ti.min(bxa, bxb) + nx * ti.min(bya, byb)
        return lane

    @ti.func
    def detect_and_partition(self, p, gen):
        """The threads kernel's detection and partition: each thread detects its grains'
        contacts into its region of the list; the regions are moved together (in thread order,
        so the list is the same whatever the timing); the bounding box, blocks, lanes and the
        counting sort are shared out too; the warm start goes onto the bodies lane by lane."""
        n = self.n
        glo, ghi = self.share(p, n)
        self.region_count[p] = 0
        self.detect_grains(glo, ghi, PER_THREAD, p)
        lo = self.x[ti.min(glo, n - 1)]
        hi = lo
        for i in range(glo, ghi):
            lo = ti.min(lo, self.x[i])
            hi = ti.max(hi, self.x[i])
        self.bpart[p] = ti.Vector([lo[0], lo[1], hi[0], hi[1]])
        gen = self.barrier(gen)
        off = 0
        m = 0
        for q in ti.static(range(self.parts)):
            if q < p:
                off += self.region_count[q]
            m += self.region_count[q]
        for q in ti.static(range(1, self.parts)):  # one thread at a time: a region moves down, never onto
            if p == q:  # one not yet moved
                for k in range(self.region_count[p]):
                    self.move_contact(off + k, p * self.region_cap + k)
            gen = self.barrier(gen)
        bl = ti.Vector([self.bpart[0][0], self.bpart[0][1]])
        bh = ti.Vector([self.bpart[0][2], self.bpart[0][3]])
        for q in ti.static(range(1, self.parts)):
            bl = ti.min(bl, ti.Vector([self.bpart[q][0], self.bpart[q][1]]))
            bh = ti.max(bh, ti.Vector([self.bpart[q][2], self.bpart[q][3]]))
        nx, ny = self.blocks(bl, bh)
        if p == 0:
            self.ist[IST.NC] = m
            self.ist[IST.NX], self.ist[IST.NY] = nx, ny
        ext = ti.max(bh - bl, 1e-300)
        sx, sy = nx / ext[0], ny / ext[1]
        for i in range(glo, ghi):
            self.g_bx[i] = ti.min(ti.cast((self.x[i][0] - bl[0]) * sx, ti.i32), nx - 1)
            self.g_by[i] = ti.min(ti.cast((self.x[i][1] - bl[1]) * sy, ti.i32), ny - 1)
        serial = nx * ny
        for q in range(serial + 1):
            self.lcount[p, q] = 0
        gen = self.barrier(gen)
        clo, chi = self.share(p, m)
        for c in range(clo, chi):
            q = self.contact_lane(c, nx, serial)
            self.c_lane[c] = q
            self.lcount[p, q] = self.lcount[p, q] + 1
        gen = self.barrier(gen)
        if p == 0:  # lanes' starts; each (thread, lane)'s first place
            acc = 0
            for q in range(serial + 1):
                self.lane_start[q] = acc
                for t in ti.static(range(self.parts)):
                    k = self.lcount[t, q]
                    self.lcount[t, q] = acc
                    acc += k
            self.lane_start[serial + 1] = acc
        gen = self.barrier(gen)
        for c in range(clo, chi):
            q = self.c_lane[c]
            self.c_order[self.lcount[p, q]] = c
            self.lcount[p, q] = self.lcount[p, q] + 1
        gen = self.barrier(gen)
        for g in range(5):  # the warm start, colour by colour, then the serial lane
            cx, cnt = self.colour_lanes(g)
            k = p
            while k < cnt:
                lane = self.lane_of(g, k, cx)
                for s in range(self.lane_start[lane], self.lane_start[lane + 1]):
                    self.warm_start(self.c_order[s])
                k += self.parts
            if cnt > 0:
                gen = self.barrier(gen)
        return gen

    @ti.func
    def finish_threads(self, p, gen, d, win):
        """The update shared out: thread p's contacts and bodies, then thread 0 adds the threads'
        wall forces and diagnostics, in thread order."""
        m = ti.cast(self.ist[IST.NC], ti.i32)
        for kw in ti.static(range(4)):
            self.fpart[p, kw] = ti.Vector([0.0, 0.0, 0.0])
        for k in ti.static(range(DIAG.size)):
            self.dpart[p, k] = 0.0
        clo, chi = self.contact_share(p, m)
        for c in range(clo, chi):
            self.finish_contact(c, d, win, PER_THREAD, p)
        blo, bhi = self.share(p, self.nb)
        self.finish_bodies(blo, bhi, d, win, PER_THREAD, p)
        gen = self.barrier(gen)
        if p == 0:
            for kw in ti.static(range(4)):
                for q in ti.static(range(self.parts)):
                    f = self.fpart[q, kw]
                    self.force[kw] = self.force[kw] + f[0]
                    if win:
                        self.force_sum[kw] = self.force_sum[kw] + f[1]
                    self.n_wall_contacts[kw] = self.n_wall_contacts[kw] + ti.cast(f[2], ti.i32)
            for k in ti.static(range(DIAG.size)):
                for q in ti.static(range(self.parts)):
                    self.diag[k] = self.diag[k] + self.dpart[q, k]
        return gen

    @ti.kernel
    def _advance_threads(self, nsteps: ti.i32, diag_last: ti.i32, window: ti.i32) -> ti.i64:
        """Up to ``nsteps`` steps on the persistent threads (stops, like the serial kernel, when
        the neighbour list must be rebuilt first); returns the steps done. Thread 0 alone: the
        rebuild check, the walls' prescribed motion; shared out: the bodies' prediction, the
        detection and partition, the sweeps, the update."""
        self.bar[0] = 0
        self.ist[IST.DONE] = 0
        for chunk in range(self.parts * PERSISTENT_CHUNKS):
            if chunk % PERSISTENT_CHUNKS == 0:
                p = chunk // PERSISTENT_CHUNKS
                gen = 0
                for s in range(nsteps):
                    if p == 0:
                        go = 0
                        if self.ist[IST.ERROR] == 0 and self.needs_rebuild() == 0:
                            if nsteps - s == window:
                                self.zero_window()
                            self.predict_walls()
                            go = 1
                        self.ist[IST.GO] = go
                    gen = self.barrier(gen)
                    if self.ist[IST.GO] == 0 or self.ist[IST.ERROR] != 0:
                        break
                    blo, bhi = self.share(p, self.nb)
                    self.predict_bodies(blo, bhi)
                    self.place_vertices(blo, ti.min(bhi, self.n))  # the grains it just moved
                    gen = self.barrier(gen)
                    if p == 0:
                        self.predict_servo()
                    gen = self.barrier(gen)
                    gen = self.detect_and_partition(p, gen)
                    if self.ist[IST.ERROR] != 0:
                        break
                    gen = self.solve_threads(p, gen)
                    d = 0
                    if diag_last != 0 and s == nsteps - 1:
                        d = 1
                    win = 0
                    if nsteps - s <= window:
                        win = 1
                    if p == 0 and win:
                        self.ist[IST.AVG_COUNT] += 1
                    gen = self.barrier(gen)
                    gen = self.finish_threads(p, gen, d, win)
                    if p == 0:
                        self.ist[IST.STEP] += 1
                        self.ist[IST.DONE] += 1
        return self.ist[IST.DONE]

    # ------------------------------------------------------------------ colours (GPU)
    @ti.kernel
    def _begin_colours(self) -> ti.i32:
        """1 when the step can start: no error, no grain moved skin/2 (the check's loop is a
        parallel one here, at the kernel's top level)."""
        self.needs_rebuild()
        go = 0
        if self.ist[IST.ERROR] == 0 and self.ist[IST.REBUILD] == 0:
            go = 1
        return go

    @ti.kernel
    def _zero_window_colours(self):
        """The averaging window's start (:meth:`zero_window`), its loops parallel ones here: on one
        GPU thread, zeroing every pair's and grain's sums would cost more than a step."""
        self.zero_window()

    @ti.kernel
    def _predict_colours(self):
        """The prediction in parallel loops (the walls' motion on one thread)."""
        ti.loop_config(serialize=True)
        for _ in range(1):
            self.predict_walls()
        for b in range(self.nb):
            self.predict_bodies(b, b + 1)
        ti.loop_config(serialize=True)
        for _ in range(1):
            self.predict_servo()
        for i in range(self.n):
            self.place_vertices(i, i + 1)

    @ti.kernel
    def _detect_colours(self):
        """Detection in a parallel loop over the grains, each contact at an atomically counted
        place (the list's order then depends on the threads' timing)."""
        self.ist[IST.NC] = 0
        for i in range(self.n):
            self.detect_grains(i, i + 1, ATOMIC, 0)
        if self.ist[IST.NC] > self.cap:
            self.ist[IST.NC] = self.cap
        self.bbox[0] = ti.Vector([1e300, 1e300, -1e300, -1e300])
        for i in range(self.n):
            ti.atomic_min(self.bbox[0][0], self.x[i][0])
            ti.atomic_min(self.bbox[0][1], self.x[i][1])
            ti.atomic_max(self.bbox[0][2], self.x[i][0])
            ti.atomic_max(self.bbox[0][3], self.x[i][1])

    @ti.kernel
    def _partition_colours(self):
        """Blocks about one contact reach across; lanes counted, started (a blocked prefix sum
        over the lanes: 156 500 at 1e6 polygons) and filled in parallel (the order within a lane
        then depends on the timing); the warm start lane by lane, colour by colour."""
        bb = self.bbox[0]
        ext = ti.max(ti.Vector([bb[2] - bb[0], bb[3] - bb[1]]), 1e-300)
        reach = self.prm[PRM.REACH]
        nx = ti.max(1, ti.cast(ext[0] / reach, ti.i32))
        ny = ti.max(1, ti.cast(ext[1] / reach, ti.i32))
        while nx * ny > self.max_lanes - 1:
            nx = ti.max(1, nx // 2)
            ny = ti.max(1, ny // 2)
        self.ist[IST.NX], self.ist[IST.NY] = nx, ny
        for i in range(self.n):
            ex = ti.max(ti.Vector([self.bbox[0][2] - self.bbox[0][0], self.bbox[0][3] - self.bbox[0][1]]), 1e-300)
            mx, my = ti.cast(self.ist[IST.NX], ti.i32), ti.cast(self.ist[IST.NY], ti.i32)
            self.g_bx[i] = ti.min(ti.cast((self.x[i][0] - self.bbox[0][0]) * mx / ex[0], ti.i32), mx - 1)
            self.g_by[i] = ti.min(ti.cast((self.x[i][1] - self.bbox[0][1]) * my / ex[1], ti.i32), my - 1)
        for q in range(self.max_lanes + 1):
            self.lane_fill[q] = 0
        for c in range(ti.cast(self.ist[IST.NC], ti.i32)):
            lane = self.contact_lane(
                c, ti.cast(self.ist[IST.NX], ti.i32), ti.cast(self.ist[IST.NX] * self.ist[IST.NY], ti.i32)
            )
            self.c_lane[c] = lane
            ti.atomic_add(self.lane_fill[lane], 1)
        # the lanes' starts (the serial lane's last): a blocked prefix sum, then the fill cursors
        prefix_sum(
            self.lane_fill,
            self.lane_start,
            ti.cast(self.ist[IST.NX] * self.ist[IST.NY], ti.i32) + 1,
            self.lane_block_sum,
        )
        for q in range(ti.cast(self.ist[IST.NX] * self.ist[IST.NY], ti.i32) + 1):
            self.lane_fill[q] = self.lane_start[q]
        for c in range(ti.cast(self.ist[IST.NC], ti.i32)):
            self.c_order[ti.atomic_add(self.lane_fill[self.c_lane[c]], 1)] = c
        for g in ti.static(range(5)):
            cx, cnt = self.colour_lanes(g)
            for k in range(cnt):
                lane = self.lane_of(g, k, cx)
                for q in range(self.lane_start[lane], self.lane_start[lane + 1]):
                    self.warm_start(self.c_order[q])

    @ti.kernel
    def _sweep_colours(self, it: ti.i32):
        """Sweep ``it`` of the step: a parallel loop over each colour's lanes, then the serial lane."""
        full = self.is_full(it)
        self.sweep_sums[0] = 0.0
        self.sweep_sums[1] = 0.0
        for g in ti.static(range(5)):  # one parallel loop a colour; the serial lane is one lane
            cx, cnt = self.colour_lanes(g)
            for k in range(cnt):
                d2, r2 = self.sweep_lane(self.lane_of(g, k, cx), full, it)
                ti.atomic_add(self.sweep_sums[0], d2)
                ti.atomic_add(self.sweep_sums[1], r2)

    @ti.kernel
    def _converged_colours(self, it: ti.i32) -> ti.i32:
        """After sweep it − 1 (a checked one): 1 when the step's solve is over (and recorded)."""
        res = 0.0
        if self.sweep_sums[1] > 0.0:
            res = ti.sqrt(self.sweep_sums[0] / self.sweep_sums[1])
        done = 0
        if res < self.prm[PRM.TOL] or it >= ti.cast(self.ist[IST.MAXIT], ti.i32) or self.ist[IST.NC] == 0:
            done = 1
            self.record_solve(it, res)
        return done

    @ti.kernel
    def _finish_colours(self, d: ti.i32, win: ti.i32):
        """The update in parallel loops over the contacts and the bodies (atomic sums)."""
        if win:
            self.ist[IST.AVG_COUNT] += 1
        for c in range(ti.cast(self.ist[IST.NC], ti.i32)):
            self.finish_contact(c, d, win, ATOMIC, 0)
        for b in range(self.nb):
            self.finish_bodies(b, b + 1, d, win, ATOMIC, 0)
        self.ist[IST.STEP] += 1

    def _advance_colours(self, nsteps: int, diag_last: int, window: int) -> int:
        """Up to ``nsteps`` steps of the colours kernel: each phase one launch (parallel loops),
        the sweeps launched from here, the residual read every ``check_every`` sweeps."""
        maxit, check = int(self.ist[IST.MAXIT]), int(self.ist[IST.CHECK])
        for s in range(nsteps):
            if not self._begin_colours():
                return s
            if nsteps - s == window:
                self._zero_window_colours()
            self._predict_colours()
            self._detect_colours()
            if int(self.ist[IST.ERROR]) != 0:
                return s
            self._partition_colours()
            it = 0
            if int(self.ist[IST.NC]) == 0:
                self._converged_colours(0)
            else:
                while True:
                    self._sweep_colours(it)
                    it += 1
                    if (it % check == 0 or it >= maxit) and self._converged_colours(it):
                        break
            self._finish_colours(int(diag_last != 0 and s == nsteps - 1), int(nsteps - s <= window))
        return nsteps
