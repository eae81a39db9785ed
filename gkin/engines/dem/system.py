"""Soft-contact DEM for disks (PFC2D's linear model), as Taichi kernels.

Assumptions
- 2D rigid disks of thickness t; m = ρπR²t, I = mR²/2 (:mod:`gkin.engines.shared.grains`).
- Contacts: PFC2D's linear law with Coulomb friction, optional viscous damping, and PFC's local
  damping (:mod:`gkin.engines.dem.law`); moments M_i = M_j = −R F_s (each its own R).
- Central differences: v(t+Δt/2) = v(t−Δt/2) + F(t)/m Δt, x(t+Δt) = x(t) + v(t+Δt/2) Δt.
- Rotation conditions: FREE; BLOCKED (ω ≡ 0, rotations frozen); bonded contacts (flag BONDED on a
  pair): the normal spring carries tension, the shear spring never slides, the pair is never lost.
- Grains with inverse mass 0 are *fixed*: they move with their prescribed velocity.
- Radius growth (the preparation, :mod:`gkin.engines.shared.preparation`): every radius is s·R with a
  common scale s that grows by the factor (1 + ε̇ Δt) a step up to 1; masses and inertias keep
  their full-size values meanwhile (the preparation's dynamics is not measured, and the time
  step stays valid), and the neighbour list is built with the full radii.

Kernels: the schedules that run this step on one thread, a CPU's threads or a GPU are
:mod:`gkin.engines.dem.schedules`; the contact law is :mod:`gkin.engines.dem.law`.
Precision: everything is f64. Positions must be (a step moves a grain by ~1e-8 m at 0.1 m from
the origin, below f32's resolution there), and so must the overlap δ = R_i + R_j − |x_i − x_j|
(1e-6 m out of 2e-3 m) and the shear spring, an accumulated sum of small increments. The
arithmetic is IEEE (:mod:`gkin.engines.shared.backend` turns Taichi's fast math off): every sum and
product is rounded as written, in the order written.
"""

import numpy as np
import taichi as ti

from gkin.core.frame import Contacts, GrainState, WallContacts, WallState
from gkin.core.timestep import contact_stiffness, time_step
from gkin.engines.dem.law import linear_contact, local_damping
from gkin.engines.dem.parameters import DIAG, ERR_OVERFLOW, IST, PASS_BLOCK, PRM
from gkin.engines.dem.schedules import Schedules
from gkin.engines.dem.walls import PRM as WALL_PRM
from gkin.engines.dem.walls import Walls
from gkin.engines.shared import walls as walls_mod
from gkin.engines.shared.broadphase import ACTIVE, BONDED, OVERFLOW, SLIDING, NeighbourList
from gkin.engines.shared.engine import BLOCKED, FREE, EngineBase, EngineError, inverse


@ti.data_oriented
class DEM(Schedules, EngineBase):
    """One DEM system: grains, neighbour list, walls. Fields are released by :meth:`release`."""

    PRM, IST, DIAG = PRM, IST, DIAG
    CHUNK_STEPS = 20000  # steps between two progress reports (one serialized launch each)

    def __init__(self, radius, mass, inertia, *, region, skin: float, threads: int = 1, r_bounds=None):
        """Prefer ``DEM.create`` (same arguments), which reuses a released system of the same shape.
        ``r_bounds`` = (r_min, r_max) of the size distribution (default: of ``radius``) sizes the
        cells and the pair list."""
        n = len(radius)
        r = np.asarray(radius, dtype=np.float64)
        r_lo, r_hi = self._bounds(r, r_bounds)
        self.n = n
        self.threads = threads
        self.kernel = self.kernel_for(n, threads)
        if self.kernel not in ("serial", "slabs", "parallel"):
            raise ValueError(f"DEM kernel {self.kernel!r}: must be 'serial', 'slabs' or 'parallel'")
        self.parts = threads if self.kernel == "slabs" else 1  # slabs of grains, one per thread
        fb = ti.FieldsBuilder()
        self.x = ti.Vector.field(2, float)
        self.v = ti.Vector.field(2, float)
        self.f = ti.Vector.field(2, float)
        fb.dense(ti.i, n).place(self.x, self.v, self.f)
        self.w = ti.field(float)
        self.theta = ti.field(float)
        self.tq = ti.field(float)
        self.radius = ti.field(float)
        self.inv_mass = ti.field(float)
        self.inv_inertia = ti.field(float)
        self.radius0 = ti.field(float)  # full-size radii (radius = scale · radius0 while growing)
        fb.dense(ti.i, n).place(self.w, self.theta, self.tq, self.radius, self.inv_mass, self.inv_inertia, self.radius0)
        self.prm = PRM.field(float, fb)
        self.ist = IST.field(ti.i64, fb)
        self.diag = DIAG.field(float, fb)
        buffered = self.kernel != "serial"
        self.nl = NeighbourList(
            n,
            r_lo,
            r_hi,
            skin,
            region,
            fb,
            sort=True,
            reverse=buffered,
            owners=self.kernel != "parallel",
            parallel=self.kernel == "parallel",
        )
        if buffered:  # a pair's force on its first grain, gathered by the second
            self.pair_f = ti.Vector.field(2, float)
            self.pair_fs = ti.field(float)
            fb.dense(ti.i, self.nl.cap).place(self.pair_f, self.pair_fs)
        if self.kernel != "parallel":  # the force pass's block sums (forces_pass), one row a slab
            self.blk_f = ti.Vector.field(2, float)  # a block's grains' force, moment, Σ|f_n|, counts
            self.blk_m, self.blk_sfn = ti.field(float), ti.field(float)
            self.blk_nc, self.blk_nsl = ti.field(ti.i32), ti.field(ti.i32)
            fb.dense(ti.ij, (self.parts, PASS_BLOCK)).place(
                self.blk_f, self.blk_m, self.blk_sfn, self.blk_nc, self.blk_nsl
            )
        if self.kernel == "slabs":
            self.boundary = ti.field(ti.i32)  # 1: some pair (i, j) has i in another slab than j
            self.boundary_list = ti.field(ti.i32)
            fb.dense(ti.i, n).place(self.boundary, self.boundary_list)
            self.diag_part = ti.field(float)  # a row of 128 B a slab: no cache line shared by two threads
            fb.dense(ti.ij, (self.parts, 16)).place(self.diag_part)
            self.bar = ti.field(ti.i64)  # the persistent threads' barrier counter
            fb.dense(ti.i, 1).place(self.bar)
        self._tmp2 = ti.Vector.field(2, float)  # the re-ordering's scratch
        self._tmp1 = ti.field(float)
        fb.dense(ti.i, n).place(self._tmp2, self._tmp1)
        self.walls = Walls(n, fb, parts=self.parts, exclusive_parts=self.kernel == "slabs")
        self._tree = fb.finalize()
        self._key = self.shape_key(r, region=region, skin=skin, threads=threads, r_bounds=r_bounds)
        self._load(radius, mass, inertia)

    # Kernels (module docstring): "serial" (one serialized launch for many steps), "slabs" (a
    # CPU's persistent threads each run the serial algorithm on a band of grains, many steps a
    # launch), "parallel" (per-grain parallel loops: the GPU's). On 2 threads here the slab kernel
    # pays from the smallest size benchmarks/dem.py measures (1.8x one thread at 2500 grains);
    # below this many grains a multi-threaded run uses the serialized kernel (not measured).
    @classmethod
    def shape_key(cls, radius, mass=None, inertia=None, *, region, skin, threads=1, r_bounds=None) -> tuple:
        """What fixes the compiled kernels: grains, radius bounds, skin, region, threads, kernel."""
        r = np.asarray(radius, dtype=np.float64)
        return (
            len(r),
            *cls._bounds(r, r_bounds),
            float(skin),
            tuple(map(float, region)),
            int(threads),
            cls.kernel_for(len(r), int(threads)),
        )

    @classmethod
    def from_config(cls, cfg, grains, region) -> "DEM":
        """The system of a run: the configuration's contact law (stiffnesses from
        :func:`gkin.core.timestep.contact_stiffness`), walls, time step; the cells and pair
        list sized by the configured size range, so runs of one configuration share kernels."""
        s, c = cfg.sample, cfg.contact
        d_mean = 0.5 * (s.d_min + s.d_max)
        sys = cls.create(
            grains.radius,
            grains.mass,
            grains.inertia,
            region=region,
            skin=cfg.time.skin * d_mean,
            threads=cfg.backend.threads,
            r_bounds=(0.5 * s.d_min, 0.5 * s.d_max),
        )
        sys.dt = cls.time_step(cfg)
        k = contact_stiffness(c)
        sys.set_contact(
            kn=k.kn,
            ks=k.ks,
            mu=c.friction,
            local_damping=c.local_damping,
            normal_damping=c.normal_damping,
            shear_damping=c.shear_damping,
        )
        sys.set_walls(
            kn=k.wall_kn,
            ks=k.wall_ks,
            mu=c.wall_friction,
            thickness=s.thickness,
            servo_alpha=cfg.consolidation.servo_gain,
            max_speed=cfg.consolidation.max_wall_speed,
        )
        sys.set_gravity((0.0, 0.0))
        return sys

    @staticmethod
    def time_step(cfg) -> float:
        return time_step(cfg)

    def _load(self, radius, mass, inertia) -> None:
        r = np.asarray(radius, dtype=np.float64)
        self.radius.from_numpy(r)
        self.radius0.from_numpy(r)
        self.prm[PRM.SCALE] = 1.0
        self.inv_mass.from_numpy(inverse(mass))
        self.inv_inertia.from_numpy(inverse(inertia))
        ids = np.arange(self.n, dtype=np.int32)
        self.nl.gid.from_numpy(ids)
        self.nl.slot.from_numpy(ids)
        self.ist[IST.REBUILD] = 1
        self._dt = 0.0
        self._released = False

    @ti.kernel
    def _reset(self):
        """Every field back to zero (a pooled system handed out again)."""
        for i in range(self.n):
            self.x[i] = ti.Vector([0.0, 0.0])
            self.v[i] = ti.Vector([0.0, 0.0])
            self.f[i] = ti.Vector([0.0, 0.0])
            self.w[i] = 0.0
            self.theta[i] = 0.0
            self.tq[i] = 0.0
            self.nl.x_ref[i] = ti.Vector([0.0, 0.0])
            for k in ti.static(range(4)):
                self.walls.fs[i, k] = 0.0
        for i in range(self.n + 1):
            self.nl.start[i] = 0
            self.nl.old_start[i] = 0
        for k in range(self.nl.cap):
            self.nl.j[k] = 0
            self.nl.flags[k] = 0
            self.nl.fs[k] = 0.0
            self.nl.old_j[k] = 0
            self.nl.old_flags[k] = 0
            self.nl.old_fs[k] = 0.0
        for k in range(PRM.size):
            self.prm[k] = 0.0
        for k in range(IST.size):
            self.ist[k] = 0
        for k in range(DIAG.size):
            self.diag[k] = 0.0
        for k in range(WALL_PRM.size):
            self.walls.prm[k] = 0.0
        for k in range(4):
            self.nl.state[k] = 0
            self.walls.pos[k] = 0.0
            self.walls.speed[k] = 0.0
            self.walls.force[k] = 0.0
            self.walls.target[k] = 0.0
            self.walls.set_speed[k] = 0.0
            self.walls.mode[k] = 0
            self.walls.n_contacts[k] = 0

    # ------------------------------------------------------------------ parameters
    def set_contact(self, *, kn, ks, mu, local_damping=0.0, normal_damping=0.0, shear_damping=0.0):
        self.prm[PRM.KN], self.prm[PRM.KS], self.prm[PRM.MU] = kn, ks, mu
        self.prm[PRM.ALPHA], self.prm[PRM.BETA_N], self.prm[PRM.BETA_S] = local_damping, normal_damping, shear_damping

    def set_walls(self, *, kn, ks, mu, thickness=1.0, servo_alpha=0.5, max_speed=0.2):
        w = self.walls
        w.prm[WALL_PRM.KN], w.prm[WALL_PRM.KS], w.prm[WALL_PRM.MU] = kn, ks, mu
        w.prm[WALL_PRM.ALPHA], w.prm[WALL_PRM.UMAX], w.prm[WALL_PRM.THICK] = servo_alpha, max_speed, thickness

    def set_compaction(self, strain_rate: float, outward_only: bool = False) -> None:
        """ε̇_max of the walls' ISOTROPIC mode, and whether they may only give way."""
        w = self.walls
        w.prm[WALL_PRM.ERATE], w.prm[WALL_PRM.OUTWARD] = strain_rate, float(outward_only)

    def set_wall(self, k: int, *, mode: int, pos=None, target=0.0, speed=0.0):
        w = self.walls
        w.mode[k] = mode
        w.target[k] = target
        w.set_speed[k] = speed
        w.speed[k] = speed
        if pos is not None:
            w.pos[k] = pos

    def set_friction(self, mu: float, wall_mu: float | None = None) -> None:
        self.prm[PRM.MU] = mu
        if wall_mu is not None:
            self.walls.prm[WALL_PRM.MU] = wall_mu

    def wall_positions(self):
        return self.walls.pos.to_numpy()

    def set_condition(self, condition: str) -> int:
        """Switch the rotation condition; 'bonded' bonds every pair in contact now (returns count)."""
        self._check_condition(condition)
        if condition == "blocked":
            self.ist[IST.CONDITION] = BLOCKED
            self._zero_spin()
            return 0
        self.ist[IST.CONDITION] = FREE
        if condition == "bonded":
            self._refresh_list()
            return int(self._bond_contacts())
        return 0

    # ------------------------------------------------------------------ the step
    @ti.func
    def pair_force(self, k, i, j, d, dist2, rsum, bonded, vi, wi, ri, mi_inv):
        """The contact force of listed pair k = (i, j), j > i, in contact (or bonded), by the
        contact law (:func:`gkin.engines.dem.law.linear_contact`): updates its shear spring and
        flags, sends the reaction to j (:meth:`send_reaction`, the kernel's). ``d`` = x_i − x_j,
        ``dist2`` = |d|², ``rsum`` = R_i + R_j; ``vi``, ``wi``, ``ri``, ``mi_inv``: grain i's
        velocity, spin, radius, inverse mass. Returns (force on i, moment on i, |F_n|, 1 if
        sliding)."""
        bn, bs = self.prm[PRM.BETA_N], self.prm[PRM.BETA_S]
        nl = self.nl
        dist = ti.sqrt(dist2)
        nrm = d / dist
        tng = ti.Vector([-nrm[1], nrm[0]])
        rj = self.radius[j]
        dv = vi - self.v[j]
        us = dv.dot(tng) - (ri * wi + rj * self.w[j])
        meff = 0.0
        if bn > 0.0 or bs > 0.0:
            isum = mi_inv + self.inv_mass[j]
            if isum > 0.0:
                meff = 1.0 / isum
        fn, spring, fs, sliding = linear_contact(
            rsum - dist,
            dv.dot(nrm),
            us,
            nl.fs[k],
            bonded,
            meff,
            self.prm[PRM.KN],
            self.prm[PRM.KS],
            self.prm[PRM.MU],
            bn,
            bs,
            self.prm[PRM.DT],
        )
        nl.fs[k] = spring
        flag = ACTIVE | bonded
        if sliding:
            flag |= SLIDING
        nl.flags[k] = flag
        fc = fn * nrm + fs * tng
        self.send_reaction(k, j, fc, fs)
        return fc, -ri * fs, ti.abs(fn), sliding

    @ti.func
    def move(self, i, force, moment, diag: ti.i32, part):
        """Central differences for grain i under its total force and moment (local damping,
        gravity, fixed grains, blocked rotations); flags a rebuild when it has moved skin/2."""
        dt = self.prm[PRM.DT]
        alpha = self.prm[PRM.ALPHA]
        g = ti.Vector([self.prm[PRM.GX], self.prm[PRM.GY]])
        im = self.inv_mass[i]
        v = self.v[i]
        if im > 0.0:
            fnet = force
            if g[0] != 0.0 or g[1] != 0.0:  # (two divisions a grain-step saved without gravity)
                fnet += g / im
            if diag:
                self.add_diag(part, DIAG.UNBAL, fnet.norm())
                self.add_diag(part, DIAG.KE, 0.5 * v.dot(v) / im)
            # local damping, branch-free: F_c − α |F_c| sign(v_c)
            fnet = local_damping(fnet, v, alpha)
            v += fnet * im * dt
            self.v[i] = v
        x = self.x[i] + v * dt
        self.x[i] = x
        if self.ist[IST.CONDITION] == BLOCKED:
            self.w[i] = 0.0
        else:
            ii = self.inv_inertia[i]
            w = self.w[i]
            if ii > 0.0:
                m = moment
                if diag:
                    self.add_diag(part, DIAG.KE, 0.5 * w * w / ii)
                m = local_damping(m, w, alpha)
                w += m * ii * dt
                self.w[i] = w
            # a plain store, not +=: in a parallel loop Taichi makes += on a field an atomic
            # (a compare-and-swap loop: measured 10 % of the slab kernel's time), and only i's
            # thread moves grain i
            self.theta[i] = self.theta[i] + w * dt
        dx = x - self.nl.x_ref[i]
        if dx.dot(dx) > 0.25 * self.nl.skin * self.nl.skin:
            self.ist[IST.REBUILD] = 1

    @ti.func
    def passes(self, lo, hi, diag: ti.i32, part):
        """Grains lo … hi − 1, block by block of ``PASS_BLOCK``: the block's forces, then its
        moves. A grain's force is complete once its own segment is done (every pair with a lower
        grain was in that grain's segment) and no pair reads a grain after its own segment, so
        this is bit for bit one fused pass that moves each grain as soon as its segment is done;
        apart, the grains of each pass do not wait on one another's square roots and moves, and
        the block stays in cache between the two."""
        b = lo
        while b < hi:
            e = ti.min(b + PASS_BLOCK, hi)
            self.forces_pass(b, e, diag, part)
            self.moves_pass(b, e, diag, part)
            b = e

    @ti.func
    def forces_pass(self, lo, hi, diag: ti.i32, part):
        """Grains lo … hi − 1 (a block of slab ``part``): the forces of their walls and half-list
        pairs, added to what the lower grains' pairs gave them (``f``, ``tq``); the reactions go to
        the pairs' second grains (:meth:`pair_force`). Three flat loops: the walls grain by grain
        (the block's sums start from them), the block's listed pairs (each pair's first grain is
        stored in the list; the sums in the block's buffers), the sums added to the grains. The
        same arithmetic in the same order as a loop over each grain's segment, bit for bit, but
        without a loop exit per grain (module docstring)."""
        bn, bs = self.prm[PRM.BETA_N], self.prm[PRM.BETA_S]
        dt = self.prm[PRM.DT]
        nl = self.nl
        for i in range(lo, hi):
            fw, mw, ncw, sfw = self.walls.contact(
                i, self.x[i], self.v[i], self.w[i], self.radius[i], self.inv_mass[i], bn, bs, dt, part
            )
            b = i - lo
            self.blk_f[part, b] = fw
            self.blk_m[part, b] = mw
            self.blk_sfn[part, b] = sfw
            self.blk_nc[part, b] = ncw
            self.blk_nsl[part, b] = 0
        # the contact test is written out here and in grain_forces: one function for both (test,
        # force, or history cleared) gave the same bits but cost 7 % at 2500 grains (measured)
        for k in range(nl.start[lo], nl.start[hi]):
            i, j = nl.owner[k], nl.j[k]
            xi, ri = self.x[i], self.radius[i]
            d = xi - self.x[j]
            rsum = ri + self.radius[j]
            dist2 = d.dot(d)
            bonded = nl.flags[k] & BONDED
            if dist2 < rsum * rsum or bonded:
                fc, mc, afn, sl = self.pair_force(
                    k, i, j, d, dist2, rsum, bonded, self.v[i], self.w[i], ri, self.inv_mass[i]
                )
                b = i - lo
                self.blk_f[part, b] = self.blk_f[part, b] + fc
                self.blk_m[part, b] = self.blk_m[part, b] + mc
                if diag:
                    self.blk_sfn[part, b] = self.blk_sfn[part, b] + afn
                    self.blk_nc[part, b] = self.blk_nc[part, b] + 1
                    self.blk_nsl[part, b] = self.blk_nsl[part, b] + sl
            elif nl.flags[k] != 0:
                nl.fs[k] = 0.0
                nl.flags[k] = 0
        for i in range(lo, hi):
            b = i - lo
            self.f[i] = self.f[i] + self.blk_f[part, b]
            self.tq[i] = self.tq[i] + self.blk_m[part, b]
            if diag:
                self.add_diag(part, DIAG.SUMFN, self.blk_sfn[part, b])
                self.add_diag(part, DIAG.NCONTACT, self.blk_nc[part, b])
                self.add_diag(part, DIAG.SLIDING, self.blk_nsl[part, b])

    @ti.func
    def moves_pass(self, lo, hi, diag: ti.i32, part):
        """Grains lo … hi − 1 move under their complete forces, which are then zeroed; in the slab
        kernel a boundary grain waits for its reactions from the other slabs (:meth:`finish_slabs`)."""
        for i in range(lo, hi):
            if not self.deferred(i):
                self.move(i, self.f[i], self.tq[i], diag, part)
                self.f[i] = ti.Vector([0.0, 0.0])
                self.tq[i] = 0.0

    @ti.func
    def grow(self):
        g = self.prm[PRM.GROW]
        if g > 0.0:
            sc = ti.min(self.prm[PRM.SCALE] * (1.0 + g), 1.0)
            self.prm[PRM.SCALE] = sc
            for i in range(self.n):
                self.radius[i] = sc * self.radius0[i]
            if sc >= 1.0:
                self.prm[PRM.GROW] = 0.0

    @ti.func
    def step(self, diag: ti.i32):
        """One step of the serialized kernel: :meth:`passes` over every grain."""
        self.grow()
        self.walls.begin_step()
        self.passes(0, self.n, diag, 0)
        self.walls.update(self.prm[PRM.DT])  # from this step's wall forces; grains do not read it
        self.ist[IST.STEP] += 1

    @ti.func
    def permute(self):
        """Move every per-grain field to the list's new order (``nl.order``: new slot → old
        slot). Forces and moments are zero between steps and are not moved."""
        for f2 in ti.static((self.x, self.v)):
            for s in range(self.n):
                self._tmp2[s] = f2[self.nl.order[s]]
            for s in range(self.n):
                f2[s] = self._tmp2[s]
        for f1 in ti.static((self.w, self.theta, self.radius, self.radius0, self.inv_mass, self.inv_inertia)):
            for s in range(self.n):
                self._tmp1[s] = f1[self.nl.order[s]]
            for s in range(self.n):
                f1[s] = self._tmp1[s]
        for k in ti.static(range(4)):
            for s in range(self.n):
                self._tmp1[s] = self.walls.fs[self.nl.order[s], k]
            for s in range(self.n):
                self.walls.fs[s, k] = self._tmp1[s]

    @ti.func
    def rebuild(self):
        """Re-order the grains along the cells, then rebuild the list (its history carried)."""
        self.nl.keep_old()
        self.nl.bin(self.x)
        self.nl.take_order()
        self.permute()
        self.nl.build(self.x, self.radius0)
        self.after_rebuild()

    @ti.func
    def rebuild_if_needed(self):
        if self.ist[IST.REBUILD] != 0:
            self.rebuild()
            self.ist[IST.REBUILD] = 0
            if self.nl.state[OVERFLOW] != 0:
                self.ist[IST.ERROR] = ERR_OVERFLOW

    # ------------------------------------------------------------------ state in and out
    def _gid(self) -> np.ndarray:
        """Grain id of each slot (the kernels' grain order changes at every list rebuild)."""
        return self.nl.gid.to_numpy()

    def _to_ids(self, a: np.ndarray) -> np.ndarray:
        """Per-slot array → per-grain-id array."""
        out = np.empty_like(a)
        out[self._gid()] = a
        return out

    def set_state(self, position, velocity=None, spin=None, rotation=None) -> None:
        """Positions, velocities, spins and rotations by grain id."""
        gid = self._gid()
        z2 = np.zeros((self.n, 2))
        z1 = np.zeros(self.n)
        for field, a in (
            (self.x, position),
            (self.v, z2 if velocity is None else velocity),
            (self.w, z1 if spin is None else spin),
            (self.theta, z1 if rotation is None else rotation),
        ):
            field.from_numpy(np.ascontiguousarray(np.asarray(a, dtype=np.float64)[gid]))
        self.ist[IST.REBUILD] = 1

    def set_fixed(self, mask) -> None:
        """Make grains in ``mask`` (by id) fixed (infinite mass and inertia, prescribed velocity)."""
        mask = np.asarray(mask, bool)[self._gid()]
        im = self.inv_mass.to_numpy()
        ii = self.inv_inertia.to_numpy()
        im[mask] = 0.0
        ii[mask] = 0.0
        self.inv_mass.from_numpy(im)
        self.inv_inertia.from_numpy(ii)

    def state(self) -> GrainState:
        """Positions, velocities, spins and rotations by grain id."""
        return GrainState(
            position=self._to_ids(self.x.to_numpy()),
            velocity=self._to_ids(self.v.to_numpy()),
            spin=self._to_ids(self.w.to_numpy()),
            rotation=self._to_ids(self.theta.to_numpy()),
        )

    def wall_state(self) -> WallState:
        """Wall positions, inward speeds and the normal force of the grains on each wall, the
        latter at the current configuration (the sum of :meth:`wall_contacts`' f_n, as the stored
        contacts are): the kernel's own ``walls.force`` is that of the last force evaluation,
        one step earlier (2 % off for the moving top wall of Tab. I)."""
        w = self.walls
        wc = self.wall_contacts()
        force = np.bincount(wc.wall.astype(np.int64), weights=wc.fn, minlength=4)
        return WallState(
            position=w.pos.to_numpy(), inward_speed=w.speed.to_numpy(), force=force, n_contacts=w.n_contacts.to_numpy()
        )

    # contacts of the current configuration
    @ti.kernel
    def _count_contacts(self) -> ti.i32:
        cnt = 0
        for i in range(self.n):
            for k in range(self.nl.start[i], self.nl.start[i + 1]):
                j = self.nl.j[k]
                d = self.x[i] - self.x[j]
                rs = self.radius[i] + self.radius[j]
                if d.dot(d) < rs * rs or (self.nl.flags[k] & BONDED):
                    cnt += 1
        return cnt

    @ti.kernel
    def _extract_contacts(
        self,
        pair: ti.types.ndarray(),
        point: ti.types.ndarray(),
        normal: ti.types.ndarray(),
        fn: ti.types.ndarray(),
        ft: ti.types.ndarray(),
        flags: ti.types.ndarray(),
    ):
        kn = self.prm[PRM.KN]
        for _ in range(1):
            m = 0
            for i in range(self.n):
                for k in range(self.nl.start[i], self.nl.start[i + 1]):
                    j = self.nl.j[k]
                    d = self.x[i] - self.x[j]
                    rs = self.radius[i] + self.radius[j]
                    if d.dot(d) < rs * rs or (self.nl.flags[k] & BONDED):
                        dist = d.norm()
                        nrm = d / dist
                        delta = rs - dist
                        # x_i − (R_i − δ/2) n, written symmetrically in i and j so that it is the
                        # same to the bit whichever of the pair the list holds first (the list of a
                        # restart and of the run it restarts may hold a pair either way round)
                        c = 0.5 * (self.x[i] + self.x[j]) + (0.5 * (self.radius[j] - self.radius[i])) * nrm
                        pair[m, 0] = i
                        pair[m, 1] = j
                        point[m, 0] = c[0]
                        point[m, 1] = c[1]
                        normal[m, 0] = nrm[0]
                        normal[m, 1] = nrm[1]
                        fn[m] = kn * delta
                        ft[m] = self.nl.fs[k]
                        flags[m] = self.nl.flags[k]
                        m += 1

    def contacts(self) -> Contacts:
        """Grain–grain contacts now: pair (i<j), contact point, normal (j→i), elastic f_n
        (tension negative for bonds), f_t (shear spring, along ẑ×n), slipping (the shear spring
        was capped at μ f_n at the last step), bonded."""
        m = int(self._count_contacts())
        pair = np.zeros((m, 2), np.int32)
        point = np.zeros((m, 2))
        normal = np.zeros((m, 2))
        fn = np.zeros(m)
        ft = np.zeros(m)
        flags = np.zeros(m, np.int32)
        if m:
            self._extract_contacts(pair, point, normal, fn, ft, flags)
            # slots → ids; the first of a pair is the lower id: the normal turns (j → i), the
            # shear force along ẑ × n and the contact point do not change with the order
            pair = self._gid()[pair].astype(np.int32)
            swap = pair[:, 0] > pair[:, 1]
            pair[swap] = pair[swap][:, ::-1]
            normal[swap] = -normal[swap]
            # canonical order (by i, then j): independent of the neighbour list's history
            order = np.lexsort((pair[:, 1], pair[:, 0]))
            pair, point, normal, fn, ft, flags = (a[order] for a in (pair, point, normal, fn, ft, flags))
        return self._contacts(pair, point, normal, fn, ft, (flags & SLIDING) != 0, (flags & BONDED) != 0)

    def wall_contacts(self) -> WallContacts:
        """Grain–wall contacts now: grain, wall, contact point, normal (into the sample), f_n, f_t."""
        st = self.state()
        x, r = st.position, self._to_ids(self.radius.to_numpy())
        wp = self.walls.pos.to_numpy()
        fsw = self._to_ids(self.walls.fs.to_numpy())
        kn = float(self.walls.prm[WALL_PRM.KN])
        pen = r[:, None] - walls_mod.gaps(x, wp)
        gi, wk = np.nonzero(pen > 0)
        nrm = walls_mod.normals()[wk]
        point = x[gi] - (r[gi] - pen[gi, wk])[:, None] * nrm
        return WallContacts(
            grain=gi.astype(np.int32),
            wall=wk.astype(np.int8),
            point=point,
            normal=nrm,
            fn=kn * pen[gi, wk],
            ft=fsw[gi, wk],
        )

    # restoring history (restart from a stored frame)
    @ti.kernel
    def _set_history(
        self,
        pair: ti.types.ndarray(),
        ft: ti.types.ndarray(),
        bonded: ti.types.ndarray(),
        sliding: ti.types.ndarray(),
        m: ti.i32,
    ) -> ti.i32:
        missing = 0
        for q in range(m):
            i, j = pair[q, 0], pair[q, 1]
            if i > j:
                i, j = j, i
            k = self.nl.find(i, j)
            if k < 0:
                missing += 1
            else:
                self.nl.fs[k] = ft[q]
                self.nl.flags[k] = ACTIVE
                if bonded[q] != 0:
                    self.nl.flags[k] |= BONDED
                if sliding[q] != 0:
                    self.nl.flags[k] |= SLIDING
        return missing

    def set_history(self, pair, ft, bonded, wall_grain=None, wall=None, wall_ft=None, sliding=None) -> None:
        """Restore the shear springs and bonds (keyed by grain pair) and the wall shear springs
        (the sliding flags only for the record: the next step recomputes them)."""
        self._refresh_list()
        slot = self.nl.slot.to_numpy()
        pair = np.ascontiguousarray(slot[np.asarray(pair, dtype=np.int64).reshape(-1, 2)], dtype=np.int32)
        m = len(pair)
        if m:
            sl = np.zeros(m, np.int32) if sliding is None else np.ascontiguousarray(sliding, dtype=np.int32)
            missing = self._set_history(
                pair, np.ascontiguousarray(ft, dtype=np.float64), np.ascontiguousarray(bonded, dtype=np.int32), sl, m
            )
            if missing:
                raise EngineError(f"{missing} stored contacts are not neighbours in this configuration")
        fsw = np.zeros((self.n, 4))
        if wall_grain is not None and len(wall_grain):
            fsw[slot[np.asarray(wall_grain)], np.asarray(wall)] = wall_ft
        self.walls.fs.from_numpy(fsw)

    def restore_contacts(self, contacts: Contacts, wall_contacts: WallContacts, bonded) -> None:
        """A stored frame's contact history: shear springs and bonds by grain pair, wall springs."""
        c, wc = contacts, wall_contacts
        self.set_history(c.pair, c.ft, bonded, wc.grain, wc.wall, wc.ft, sliding=c.slipping)

    def set_wall_speeds(self, speeds) -> None:
        """Inward speeds of the four walls (the servo recomputes a servo wall's at its next step)."""
        self.walls.speed.from_numpy(np.asarray(speeds, dtype=np.float64))

    def restore_walls(self, inward_speed, force) -> None:
        """The walls' last speeds and forces, for the record: the first step recomputes both."""
        self.walls.force.from_numpy(np.asarray(force, dtype=np.float64))
        self.walls.speed.from_numpy(np.asarray(inward_speed, dtype=np.float64))

    @ti.kernel
    def _bond_contacts(self) -> ti.i32:
        cnt = 0
        for i in range(self.n):
            for k in range(self.nl.start[i], self.nl.start[i + 1]):
                j = self.nl.j[k]
                d = self.x[i] - self.x[j]
                rs = self.radius[i] + self.radius[j]
                if d.dot(d) < rs * rs:
                    self.nl.flags[k] |= BONDED | ACTIVE
                    cnt += 1
        return cnt
