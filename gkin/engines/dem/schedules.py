"""The DEM's schedules: how one step of :mod:`gkin.engines.dem.system` is run on one thread, on
a CPU's threads or on a GPU, and where a pair's reaction goes in each. The physics is the same
in all three (the contact law, :mod:`gkin.engines.dem.law`; the move), so is the trajectory.

Kernels (:meth:`DEM.kernel_for`; all give the same trajectory but for the order the walls'
forces are summed in, and on one machine usually bit for bit):
- ``serial`` (one thread, and any run below ``PARALLEL_MIN_GRAINS`` grains on a CPU):
  :meth:`DEM.advance` runs many steps inside one serialized kernel (one launch per chunk; the
  Verlet list is rebuilt in-kernel when a grain has moved skin/2). Two passes a step, block by
  block of grains: the forces (pairs are a half list: each pair once, its reaction straight to
  the second grain), then the moves; the same arithmetic as moving each grain once its own
  segment is done (no later pair reads a moved grain), but each pass's grains are independent
  of one another, so the CPU overlaps them (measured 1.2× the one fused pass at 2500 grains).
  The force pass is one flat loop over a block's pairs (each pair's first grain stored in the
  list, the block's grains' sums in buffers), not a loop over each grain's segment: the same
  bits, without a loop exit per grain, whose pattern the CPU learns at a few thousand grains and
  not at tens of thousands (1.07–1.11× at 20000 grains, 0.99–1.04× at 2500 and 1e5: benchmarks/log/2026-12-15_to_18.md).
- ``slabs`` (a CPU's threads, from ``PARALLEL_MIN_GRAINS``): each thread runs that serial pass
  over a slab of grains (a band of cells: grains are sorted along the cells at every rebuild);
  a grain with a pair from another slab (a *boundary* grain) takes its reactions from the
  pairs' buffer after the pass, in the serial order. Persistent threads (:mod:`gkin.engines.shared.spin`):
  one launch runs steps until the neighbour list must be rebuilt, the threads meeting at two
  spin barriers a step (after the pass; after thread 0 has moved the boundary grains and the
  walls).
- ``parallel`` (a GPU): per-grain parallel loops, forces then gather-and-move, no float atomics
  on the grains (only the four walls' force sums are atomic).

:class:`Schedules` is the DEM system's mixin: its kernels, what a schedule decides inside the
step (:meth:`Schedules.send_reaction`, :meth:`Schedules.add_diag`, :meth:`Schedules.deferred`,
:meth:`Schedules.after_rebuild`) and ``_run`` (:meth:`gkin.engines.shared.engine.EngineBase.advance`).
"""

import taichi as ti

from gkin.engines.dem.parameters import DIAG, ERR_OVERFLOW, ERR_THREADS, IST, PRM
from gkin.engines.shared.broadphase import BONDED
from gkin.engines.shared.engine import EngineError
from gkin.engines.shared.spin import PERSISTENT_CHUNKS, spin_barrier


class Schedules:
    """The kernels of a DEM system and the schedule's choices inside its step (module docstring);
    ``kernel`` ("serial", "slabs" or "parallel") is fixed when the system is compiled."""

    @ti.func
    def send_reaction(self, k, j, fc, fs):
        """The reaction −F_c, −R_j F_s of pair k = (i, j) on its second grain j: straight into
        f[j] in the serialized kernel (no race, no atomic) and for a grain of i's own slab; into
        the pair's buffer for j to gather (:meth:`gather`) in the parallel kernel (no float
        atomics) and for a slab's boundary grains."""
        rj = self.radius[j]
        if ti.static(self.kernel == "serial"):
            self.f[j] = self.f[j] - fc
            self.tq[j] = self.tq[j] - rj * fs
        elif ti.static(self.kernel == "parallel"):
            self.pair_f[k] = fc
            self.pair_fs[k] = fs
        else:
            if self.boundary[j]:
                self.pair_f[k] = fc
                self.pair_fs[k] = fs
            else:  # j is in i's slab, and only i's thread touches it
                self.f[j] = self.f[j] - fc
                self.tq[j] = self.tq[j] - rj * fs

    @ti.func
    def deferred(self, i):
        """Grain i moves after the pass, once its reactions from other slabs are in (a slab's
        boundary grain, :meth:`finish_slabs`)."""
        defer = False
        if ti.static(self.kernel == "slabs"):
            defer = self.boundary[i] != 0
        return defer

    @ti.func
    def after_rebuild(self):
        """What a schedule needs of a new neighbour list: the slab kernel's boundary grains."""
        if ti.static(self.kernel == "slabs"):
            self.mark_boundaries()

    PARALLEL_MIN_GRAINS = 2500
    THREADS_KERNEL, GPU_KERNEL = "slabs", "parallel"

    # Taichi compiles kernels per instance (a few seconds each): a released system is kept and
    # handed out again for the same compile-time shape, so a worker running many runs of one
    # size, or a test suite, compiles once.
    _POOL: dict = {}  # see gkin.engines.shared.pool

    @ti.func
    def grain_forces(self, i, part):
        """The parallel kernel's: forces of the walls and of grain i's half-list pairs (j > i) on
        i (:meth:`pair_force`). Returns (force, moment, contacts, Σ|f_n|, sliding contacts)."""
        bn, bs = self.prm[PRM.BETA_N], self.prm[PRM.BETA_S]
        dt = self.prm[PRM.DT]
        nl = self.nl
        xi, vi, wi, ri = self.x[i], self.v[i], self.w[i], self.radius[i]
        mi_inv = self.inv_mass[i]
        fi, mom_i, nc, sfn = self.walls.contact(i, xi, vi, wi, ri, mi_inv, bn, bs, dt, part)
        nsl = 0
        for k in range(nl.start[i], nl.start[i + 1]):
            j = nl.j[k]
            d = xi - self.x[j]
            rsum = ri + self.radius[j]
            dist2 = d.dot(d)
            bonded = nl.flags[k] & BONDED
            if dist2 < rsum * rsum or bonded:
                fc, mc, afn, sl = self.pair_force(k, i, j, d, dist2, rsum, bonded, vi, wi, ri, mi_inv)
                fi += fc
                mom_i += mc
                nsl += sl
                nc += 1
                sfn += afn
            elif nl.flags[k] != 0:
                nl.fs[k] = 0.0
                nl.flags[k] = 0
        return fi, mom_i, nc, sfn, nsl

    @ti.func
    def add_diag(self, part, slot: ti.template(), value):
        """Diagnostics: the slab kernel sums each slab apart (added in order at the step's end)."""
        if ti.static(self.kernel == "slabs"):
            self.diag_part[part, slot] = self.diag_part[part, slot] + value  # the slab's thread's own
        else:
            self.diag[slot] += value  # atomic in the parallel kernel

    @ti.func
    def gather(self, j):
        """Force and moment on grain j from its buffered pairs (i, j), in increasing i (the
        serialized kernel's order), plus its own (in f[j], tq[j])."""
        nl = self.nl
        acc = ti.Vector([0.0, 0.0])
        acc_t = 0.0
        rj = self.radius[j]
        for r in range(nl.rev_start[j], nl.rev_start[j + 1]):
            k = nl.rev_k[r]
            if nl.flags[k] != 0:  # in contact at this step
                acc = acc - self.pair_f[k]
                acc_t = acc_t - rj * self.pair_fs[k]
        return acc + self.f[j], acc_t + self.tq[j]

    @ti.func
    def slab_of(self, i):
        out = 0
        for q in ti.static(range(1, self.parts)):
            if i >= q * self.n // self.parts:
                out = q
        return out

    @ti.func
    def mark_boundaries(self):
        """Slab kernel: flag (and list) the grains with a pair from another slab."""
        nl = self.nl
        for i in range(self.n):
            self.boundary[i] = 0
        for i in range(self.n):
            si = self.slab_of(i)
            for k in range(nl.start[i], nl.start[i + 1]):
                j = nl.j[k]
                if self.slab_of(j) != si:
                    self.boundary[j] = 1
        for _ in range(1):
            m = 0
            for i in range(self.n):
                if self.boundary[i]:
                    self.boundary_list[m] = i
                    m += 1
            self.ist[IST.N_BOUNDARY] = m

    @ti.kernel
    def _advance_serial(self, nsteps: ti.i32, diag_last: ti.i32):
        ti.loop_config(serialize=True)
        for s in range(nsteps):
            if self.ist[IST.ERROR] == 0:
                self.rebuild_if_needed()
                if self.ist[IST.ERROR] == 0:
                    d = 0
                    if diag_last != 0 and s == nsteps - 1:
                        d = 1
                    self.step(d)

    @ti.func
    def grow_parallel(self, growing: ti.template()):
        if ti.static(growing):
            g = self.prm[PRM.GROW]
            sc = ti.min(self.prm[PRM.SCALE] * (1.0 + g), 1.0)
            self.prm[PRM.SCALE] = sc
            if sc >= 1.0:
                self.prm[PRM.GROW] = 0.0
            for i in range(self.n):
                self.radius[i] = self.prm[PRM.SCALE] * self.radius0[i]

    @ti.func
    def barrier(self, gen):
        """Wait until every thread has arrived here (the gen-th barrier of this launch)."""
        return spin_barrier(self.bar, self.parts, gen, self.ist, IST.ERROR, ERR_THREADS)

    @ti.func
    def finish_slabs(self, diag):
        """Thread 0, after every slab's pass: the boundary grains gather their reactions (in the
        serial order) and move; the slabs' diagnostics are added in slab order; the walls move."""
        for q in range(ti.cast(self.ist[IST.N_BOUNDARY], ti.i32)):
            j = self.boundary_list[q]
            fj, mj = self.gather(j)
            self.move(j, fj, mj, diag, self.slab_of(j))
            self.f[j] = ti.Vector([0.0, 0.0])
            self.tq[j] = 0.0
        if diag:
            for k in ti.static(range(DIAG.size)):
                tot = 0.0
                for p in ti.static(range(self.parts)):
                    tot += self.diag_part[p, k]
                    self.diag_part[p, k] = 0.0
                self.diag[k] = self.diag[k] + tot
        self.walls.update(self.prm[PRM.DT])
        self.ist[IST.STEP] = self.ist[IST.STEP] + 1

    @ti.kernel
    def _advance_slabs(self, nsteps: ti.i32, diag_last: ti.i32, growing: ti.template()) -> ti.i64:
        """Up to ``nsteps`` steps on persistent threads, one a slab (the serial pass over its band
        of cells, :meth:`step`'s), thread 0 alone growing the radii, resetting the walls' sums and
        then :meth:`finish_slabs`. Stops, like the serial kernel, when the neighbour list must be
        rebuilt first (or on an error); returns the steps done."""
        self.bar[0] = 0
        self.ist[IST.DONE] = 0
        for chunk in range(self.parts * PERSISTENT_CHUNKS):
            if chunk % PERSISTENT_CHUNKS == 0:
                p = chunk // PERSISTENT_CHUNKS
                lo, hi = p * self.n // self.parts, (p + 1) * self.n // self.parts
                gen = 0
                for s in range(nsteps):
                    if p == 0:
                        go = 0
                        if self.ist[IST.ERROR] == 0 and self.ist[IST.REBUILD] == 0:
                            self.grow_parallel(growing)  # (its loop a serial one here, on thread 0)
                            self.walls.begin_step()
                            go = 1
                        self.ist[IST.GO] = go
                    gen = self.barrier(gen)
                    if self.ist[IST.GO] == 0 or self.ist[IST.ERROR] != 0:
                        break
                    d = 0
                    if diag_last != 0 and s == nsteps - 1:
                        d = 1
                    self.passes(lo, hi, d, p)
                    gen = self.barrier(gen)
                    if self.ist[IST.ERROR] != 0:
                        break
                    if p == 0:
                        self.finish_slabs(d)
                        self.ist[IST.DONE] = self.ist[IST.DONE] + 1
        return self.ist[IST.DONE]

    @ti.kernel
    def _step_parallel(self, diag: ti.i32, growing: ti.template()) -> ti.i64:
        """One step of per-grain parallel loops (the GPU's): walls reset (serial), forces
        (parallel), gather and move (parallel), walls' servo and move (serial)."""
        self.grow_parallel(growing)
        self.walls.begin_step()
        for i in range(self.n):
            fi, mom_i, nc, sfn, nsl = self.grain_forces(i, 0)
            self.f[i] = fi
            self.tq[i] = mom_i
            if diag:
                self.diag[DIAG.SUMFN] += sfn
                self.diag[DIAG.NCONTACT] += nc
                self.diag[DIAG.SLIDING] += nsl
        for j in range(self.n):
            fj, mj = self.gather(j)
            self.move(j, fj, mj, diag, 0)
        self.walls.update(self.prm[PRM.DT])
        self.ist[IST.STEP] += 1
        return self.ist[IST.REBUILD]

    @ti.kernel
    def _rebuild_kernel(self):
        self.rebuild()

    @ti.kernel
    def _rebuild_serial(self):
        ti.loop_config(serialize=True)
        for _ in range(1):
            self.rebuild()

    def _refresh_list(self) -> None:
        """Rebuild the neighbour list now (from the current positions)."""
        if self.kernel == "serial":
            self._rebuild_serial()
        else:
            self._rebuild_kernel()
        self.ist[IST.REBUILD] = 0
        if self._list_overflowed():
            self.ist[IST.ERROR] = ERR_OVERFLOW
        self._check()

    ERRORS = {
        ERR_THREADS: "the slab kernel's {self.parts} threads did not meet at a barrier within about a minute: "
        "[backend] threads must not exceed the cores free for this run",
        ERR_OVERFLOW: "neighbour list overflow: more than {self.nl.cap} pairs; grains overlap far more "
        "than a DEM contact should (time step or stiffness too small for the loading?)",
    }

    def _run(self, nsteps: int, diagnostics: bool) -> None:
        """``nsteps`` steps of the system's kernel; diagnostics gathered on the last one."""
        growing = bool(self.prm[PRM.GROW] > 0.0)  # (once it stops, a grown step changes nothing)
        if self.kernel == "serial":
            self._advance_serial(nsteps, int(diagnostics))
        elif self.kernel == "slabs":
            left = nsteps
            while left > 0:
                if self.ist[IST.REBUILD]:
                    self._refresh_list()
                done = int(self._advance_slabs(left, int(diagnostics), growing))
                self._check()
                if done == 0 and not self.ist[IST.REBUILD]:
                    raise EngineError("the slab kernel made no step and asked for no rebuild")
                left -= done
        else:
            rebuild = self.ist[IST.REBUILD]
            for s in range(nsteps):
                if rebuild:
                    self._refresh_list()
                rebuild = self._step_parallel(int(diagnostics and s == nsteps - 1), growing)
