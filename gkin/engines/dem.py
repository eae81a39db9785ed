"""Soft-contact DEM for disks (PFC2D's linear model), as Taichi kernels.

Assumptions
- 2D rigid disks of thickness t; m = ρπR²t, I = mR²/2 (:mod:`gkin.engines.grains`).
- Contact (i, j), normal n from j to i, t = ẑ × n = (−n_y, n_x), overlap δ = R_i + R_j − |x_i − x_j|:
  F_n = k_n δ (+ viscous −c_n u̇_n), repulsive along n on i.
  Slip rate of i on j at the contact: u̇_s = (v_i − v_j)·t − (R_i ω_i + R_j ω_j);
  incremental shear spring F_s ← F_s − k_s u̇_s Δt, then |F_s| ≤ μ F_n (at the limit the contact
  is *sliding*). F_s is stored as the scalar component along t, so it turns with the normal.
  Force on i: F_n n + F_s t (on j the opposite); moments: M_i = M_j = −R F_s (each its own R).
- Viscous damping (optional): c = 2β sqrt(m* k), m* = m_i m_j/(m_i + m_j). The restitution of a
  head-on collision is then e = exp(−πβ/√(1−β²)).
- Local non-viscous damping (PFC): F_c ← F_c − α |F_c| sign(v_c) per component and for the moment.
- Central differences: v(t+Δt/2) = v(t−Δt/2) + F(t)/m Δt, x(t+Δt) = x(t) + v(t+Δt/2) Δt.
- Rotation conditions: FREE; BLOCKED (ω ≡ 0, rotations frozen); bonded contacts (flag BONDED on a
  pair): the normal spring carries tension, the shear spring never slides, the pair is never lost.
- Grains with inverse mass 0 are *fixed*: they move with their prescribed velocity.
- Radius growth (the preparation, :mod:`gkin.engines.preparation`): every radius is s·R with a
  common scale s that grows by the factor (1 + ε̇ Δt) a step up to 1; masses and inertias keep
  their full-size values meanwhile (the preparation's dynamics is not measured, and the time
  step stays valid), and the neighbour list is built with the full radii.

Speed: with one thread, :meth:`DEM.advance` runs many steps inside one serialized kernel (one
launch per chunk; the Verlet list is rebuilt in-kernel when a grain has moved skin/2). With more
threads, each step is one parallel kernel launch (a launch costs ~100 µs here, so this only pays
for large N or on a GPU).
"""


import numpy as np
import taichi as ti

from gkin.engines import walls as walls_mod
from gkin.engines.broadphase import ACTIVE, BONDED, OVERFLOW, REBUILDS, SLIDING, NeighbourList
from gkin.engines.engine import BLOCKED, FREE, EngineBase, EngineError, inverse, unbalanced_ratio
from gkin.engines.slots import Slots
from gkin.timestep import contact_stiffness, time_step
from gkin.engines.walls import PRM as WALL_PRM
from gkin.engines.walls import Walls

# float parameters
PRM = Slots("DT", "KN", "KS", "MU", "ALPHA", "BETA_N", "BETA_S", "GX", "GY", "SCALE", "GROW")
# int state
IST = Slots("CONDITION", "REBUILD", "ERROR", "STEP")
# diagnostics (accumulated on the last step of a chunk)
DIAG = Slots("UNBAL", "SUMFN", "NCONTACT", "KE", "SLIDING")

ERR_OVERFLOW = 1


@ti.data_oriented
class DEM(EngineBase):
    """One DEM system: grains, neighbour list, walls. Fields are released by :meth:`release`."""

    PRM, IST = PRM, IST
    CHUNK_STEPS = 20000  # steps between two progress reports (one serialized launch each)

    def __init__(self, radius, mass, inertia, *, region, skin: float, threads: int = 1, r_bounds=None):
        """Prefer :meth:`create`, which reuses a released system of the same shape.
        ``r_bounds`` = (r_min, r_max) of the size distribution (default: of ``radius``) sizes the
        cells and the pair list."""
        n = len(radius)
        r = np.asarray(radius, dtype=np.float64)
        r_lo, r_hi = self._bounds(r, r_bounds)
        self.n = n
        self.threads = threads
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
        fb.dense(ti.i, n).place(self.w, self.theta, self.tq, self.radius, self.inv_mass, self.inv_inertia,
                                self.radius0)
        self.prm = PRM.field(float, fb)
        self.ist = IST.field(ti.i64, fb)
        self.diag = DIAG.field(float, fb)
        self.nl = NeighbourList(n, r_lo, r_hi, skin, region, fb)
        self.walls = Walls(n, fb)
        self._tree = fb.finalize()
        self._key = self.shape_key(r, region, skin, threads, r_bounds)
        self._load(radius, mass, inertia)

    # Taichi compiles kernels per instance (a few seconds each): a released system is kept and
    # handed out again for the same compile-time shape, so a worker running many runs of one
    # size, or a test suite, compiles once.
    _POOL: dict = {}  # see gkin.engines.pool

    @classmethod
    def shape_key(cls, radius, region, skin, threads, r_bounds=None) -> tuple:
        r = np.asarray(radius, dtype=np.float64)
        return (len(r), *cls._bounds(r, r_bounds), float(skin), tuple(map(float, region)), int(threads))

    @classmethod
    def create(cls, radius, mass, inertia, *, region, skin: float, threads: int = 1, r_bounds=None) -> "DEM":
        key = cls.shape_key(radius, region, skin, threads, r_bounds)
        sys = cls._idle(key)
        if sys is not None:
            sys._reset()
            sys._load(radius, mass, inertia)
            return sys
        return cls(radius, mass, inertia, region=region, skin=skin, threads=threads, r_bounds=r_bounds)

    @classmethod
    def from_config(cls, cfg, grains, region) -> "DEM":
        """The system of a run: the configuration's contact law (stiffnesses from
        :func:`gkin.timestep.contact_stiffness`), walls, time step; the cells and pair
        list sized by the configured size range, so runs of one configuration share kernels."""
        s, c = cfg.sample, cfg.contact
        d_mean = 0.5 * (s.d_min + s.d_max)
        sys = cls.create(grains.radius, grains.mass, grains.inertia, region=region, skin=cfg.time.skin * d_mean,
                         threads=cfg.backend.threads, r_bounds=(0.5 * s.d_min, 0.5 * s.d_max))
        sys.dt = cls.time_step(cfg)
        k = contact_stiffness(c)
        sys.set_contact(kn=k.kn, ks=k.ks, mu=c.friction, local_damping=c.local_damping,
                        normal_damping=c.normal_damping, shear_damping=c.shear_damping)
        sys.set_walls(kn=k.wall_kn, ks=k.wall_ks, mu=c.wall_friction, thickness=s.thickness,
                      servo_alpha=cfg.consolidation.servo_gain, max_speed=cfg.consolidation.max_wall_speed)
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
    def forces(self, diag: ti.i32):
        dt = self.prm[PRM.DT]
        kn, ks, mu = self.prm[PRM.KN], self.prm[PRM.KS], self.prm[PRM.MU]
        bn, bs = self.prm[PRM.BETA_N], self.prm[PRM.BETA_S]
        nl = self.nl
        for i in range(self.n):
            xi, vi, wi, ri = self.x[i], self.v[i], self.w[i], self.radius[i]
            mi_inv = self.inv_mass[i]
            mass_i = 0.0
            if mi_inv > 0.0:
                mass_i = 1.0 / mi_inv
            fw, mw, ncw, sfnw = self.walls.contact(i, xi, vi, wi, ri, mass_i, bn, bs, dt)
            fi = fw
            mom_i = mw
            nc = ncw
            sfn = sfnw
            nsl = 0
            for k in range(nl.start[i], nl.start[i + 1]):
                j = nl.j[k]
                d = xi - self.x[j]
                rsum = ri + self.radius[j]
                dist2 = d.dot(d)
                bonded = nl.flags[k] & BONDED
                if dist2 < rsum * rsum or bonded:
                    dist = ti.sqrt(dist2)
                    nrm = d / dist
                    tng = ti.Vector([-nrm[1], nrm[0]])
                    rj = self.radius[j]
                    dv = vi - self.v[j]
                    us = dv.dot(tng) - (ri * wi + rj * self.w[j])
                    fn = kn * (rsum - dist)
                    meff = 0.0
                    if bn > 0.0 or bs > 0.0:
                        isum = mi_inv + self.inv_mass[j]
                        if isum > 0.0:
                            meff = 1.0 / isum
                    if bn > 0.0:
                        fn -= 2.0 * bn * ti.sqrt(meff * kn) * dv.dot(nrm)
                    fs = nl.fs[k] - ks * us * dt
                    flag = ACTIVE | bonded
                    if not bonded:
                        limit = mu * ti.max(fn, 0.0)
                        if ti.abs(fs) >= limit:
                            fs = ti.math.sign(fs) * limit
                            flag |= SLIDING
                            nsl += 1
                    nl.fs[k] = fs
                    nl.flags[k] = flag
                    if bs > 0.0 and not (flag & SLIDING):
                        fs -= 2.0 * bs * ti.sqrt(meff * ks) * us
                    fc = fn * nrm + fs * tng
                    fi += fc
                    mom_i += -ri * fs
                    if ti.static(self.threads == 1):
                        # serialized kernel: no race, so no atomic (a float CAS loop on the CPU)
                        self.f[j] = self.f[j] - fc
                        self.tq[j] = self.tq[j] - rj * fs
                    else:
                        self.f[j] -= fc
                        self.tq[j] += -rj * fs
                    nc += 1
                    sfn += ti.abs(fn)
                elif nl.flags[k] != 0:
                    nl.fs[k] = 0.0
                    nl.flags[k] = 0
            if ti.static(self.threads == 1):
                self.f[i] = self.f[i] + fi
                self.tq[i] = self.tq[i] + mom_i
            else:
                self.f[i] += fi
                self.tq[i] += mom_i
            if diag:
                self.diag[DIAG.SUMFN] += sfn
                self.diag[DIAG.NCONTACT] += nc
                self.diag[DIAG.SLIDING] += nsl

    @ti.func
    def integrate(self, diag: ti.i32):
        dt = self.prm[PRM.DT]
        alpha = self.prm[PRM.ALPHA]
        g = ti.Vector([self.prm[PRM.GX], self.prm[PRM.GY]])
        blocked = self.ist[IST.CONDITION] == BLOCKED
        half_skin2 = (0.5 * self.nl.skin) ** 2
        for i in range(self.n):
            im = self.inv_mass[i]
            v = self.v[i]
            if im > 0.0:
                fnet = self.f[i] + g / im
                if diag:
                    self.diag[DIAG.UNBAL] += fnet.norm()
                    self.diag[DIAG.KE] += 0.5 * v.dot(v) / im
                for c in ti.static(range(2)):
                    if v[c] > 0.0:
                        fnet[c] -= alpha * ti.abs(fnet[c])
                    elif v[c] < 0.0:
                        fnet[c] += alpha * ti.abs(fnet[c])
                v += fnet * im * dt
                self.v[i] = v
            x = self.x[i] + v * dt
            self.x[i] = x
            if blocked:
                self.w[i] = 0.0
            else:
                ii = self.inv_inertia[i]
                w = self.w[i]
                if ii > 0.0:
                    m = self.tq[i]
                    if diag:
                        self.diag[DIAG.KE] += 0.5 * w * w / ii
                    if w > 0.0:
                        m -= alpha * ti.abs(m)
                    elif w < 0.0:
                        m += alpha * ti.abs(m)
                    w += m * ii * dt
                    self.w[i] = w
                self.theta[i] += w * dt
            self.f[i] = ti.Vector([0.0, 0.0])
            self.tq[i] = 0.0
            dx = x - self.nl.x_ref[i]
            if dx.dot(dx) > half_skin2:
                self.ist[IST.REBUILD] = 1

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
        self.grow()
        self.walls.begin_step()
        self.forces(diag)
        self.walls.update(self.prm[PRM.DT])
        self.integrate(diag)
        self.ist[IST.STEP] += 1

    @ti.func
    def rebuild_if_needed(self):
        if self.ist[IST.REBUILD] != 0:
            self.nl.rebuild(self.x, self.radius0)
            self.ist[IST.REBUILD] = 0
            if self.nl.state[OVERFLOW] != 0:
                self.ist[IST.ERROR] = ERR_OVERFLOW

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

    @ti.kernel
    def _step_parallel(self, diag: ti.i32) -> ti.i64:
        self.step(diag)
        return self.ist[IST.REBUILD]

    @ti.kernel
    def _rebuild_kernel(self):
        self.nl.rebuild(self.x, self.radius0)

    @ti.kernel
    def _rebuild_serial(self):
        ti.loop_config(serialize=True)
        for _ in range(1):
            self.nl.rebuild(self.x, self.radius0)

    @ti.kernel
    def _zero_diag(self):
        for k in range(DIAG.size):
            self.diag[k] = 0.0

    def _refresh_list(self) -> None:
        """Rebuild the neighbour list now (from the current positions)."""
        if self.threads == 1:
            self._rebuild_serial()
        else:
            self._rebuild_kernel()
        self.ist[IST.REBUILD] = 0
        if self._list_overflowed():
            self.ist[IST.ERROR] = ERR_OVERFLOW
        self._check()

    def _check(self) -> None:
        if self.ist[IST.ERROR] == ERR_OVERFLOW:
            raise EngineError(
                f"neighbour list overflow: more than {self.nl.cap} pairs; grains overlap far more "
                "than a DEM contact should (time step or stiffness too small for the loading?)"
            )

    def advance(self, nsteps: int, diagnostics: bool = True) -> dict:
        """Run ``nsteps`` steps; diagnostics are gathered on the last one."""
        self._require_live()
        self._zero_diag()
        if nsteps <= 0:
            return self.diagnostics(False)
        if self.threads == 1:
            self._advance_serial(nsteps, int(diagnostics))
        else:
            rebuild = self.ist[IST.REBUILD]
            for s in range(nsteps):
                if rebuild:
                    self._refresh_list()
                rebuild = self._step_parallel(int(diagnostics and s == nsteps - 1))
        self._check()
        return self.diagnostics(diagnostics)

    def diagnostics(self, valid: bool = True) -> dict:
        d = self.diag.to_numpy()
        nc = d[DIAG.NCONTACT]
        ratio = unbalanced_ratio(d[DIAG.UNBAL], self.n, d[DIAG.SUMFN], nc)
        return {
            "unbalanced_ratio": ratio if valid else float("nan"),
            "kinetic_energy": float(d[DIAG.KE]) if valid else float("nan"),
            "n_contacts": int(nc),
            "n_sliding": int(d[DIAG.SLIDING]),
            "rebuilds": int(self.nl.state[REBUILDS]),
        }

    # ------------------------------------------------------------------ state in and out
    def set_state(self, position, velocity=None, spin=None, rotation=None) -> None:
        self.x.from_numpy(np.ascontiguousarray(position, dtype=np.float64))
        z2 = np.zeros((self.n, 2))
        z1 = np.zeros(self.n)
        self.v.from_numpy(np.ascontiguousarray(z2 if velocity is None else velocity, dtype=np.float64))
        self.w.from_numpy(np.ascontiguousarray(z1 if spin is None else spin, dtype=np.float64))
        self.theta.from_numpy(np.ascontiguousarray(z1 if rotation is None else rotation, dtype=np.float64))
        self.ist[IST.REBUILD] = 1

    def set_fixed(self, mask) -> None:
        """Make grains in ``mask`` fixed (infinite mass and inertia, prescribed velocity)."""
        mask = np.asarray(mask, bool)
        im = self.inv_mass.to_numpy()
        ii = self.inv_inertia.to_numpy()
        im[mask] = 0.0
        ii[mask] = 0.0
        self.inv_mass.from_numpy(im)
        self.inv_inertia.from_numpy(ii)

    def state(self) -> dict:
        return {
            "position": self.x.to_numpy(),
            "velocity": self.v.to_numpy(),
            "spin": self.w.to_numpy(),
            "rotation": self.theta.to_numpy(),
        }

    def wall_state(self) -> dict:
        """Wall positions, inward speeds and the normal force of the grains on each wall, the
        latter at the current configuration (the sum of :meth:`wall_contacts`' f_n, as the stored
        contacts are): the kernel's own ``walls.force`` is that of the last force evaluation,
        one step earlier (2 % off for the moving top wall of Tab. I)."""
        w = self.walls
        wc = self.wall_contacts()
        force = np.bincount(wc["wall"].astype(np.int64), weights=wc["fn"], minlength=4)
        return {"pos": w.pos.to_numpy(), "speed": w.speed.to_numpy(), "force": force,
                "n_contacts": w.n_contacts.to_numpy()}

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
    def _extract_contacts(self, pair: ti.types.ndarray(), point: ti.types.ndarray(),
                          normal: ti.types.ndarray(), fn: ti.types.ndarray(),
                          ft: ti.types.ndarray(), flags: ti.types.ndarray()):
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
                        c = self.x[i] - (self.radius[i] - 0.5 * delta) * nrm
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

    def contacts(self) -> dict:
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
            # canonical order (by i, then j): independent of the neighbour list's history
            order = np.lexsort((pair[:, 1], pair[:, 0]))
            pair, point, normal, fn, ft, flags = (a[order] for a in (pair, point, normal, fn, ft, flags))
        return {"pair": pair, "point": point, "normal": normal, "fn": fn, "ft": ft,
                "slipping": (flags & SLIDING) != 0, "bonded": (flags & BONDED) != 0}

    def wall_contacts(self) -> dict:
        """Grain–wall contacts now: grain, wall, contact point, normal (into the sample), f_n, f_t."""
        st = self.state()
        x, r = st["position"], self.radius.to_numpy()
        wp = self.walls.pos.to_numpy()
        fsw = self.walls.fs.to_numpy()
        kn = float(self.walls.prm[WALL_PRM.KN])
        pen = r[:, None] - walls_mod.gaps(x, wp)
        gi, wk = np.nonzero(pen > 0)
        nrm = walls_mod.normals()[wk]
        point = x[gi] - (r[gi] - pen[gi, wk])[:, None] * nrm
        return {"grain": gi.astype(np.int32), "wall": wk.astype(np.int8), "point": point,
                "normal": nrm, "fn": kn * pen[gi, wk], "ft": fsw[gi, wk]}

    # restoring history (restart from a stored frame)
    @ti.kernel
    def _set_history(self, pair: ti.types.ndarray(), ft: ti.types.ndarray(), bonded: ti.types.ndarray(),
                     sliding: ti.types.ndarray(), m: ti.i32) -> ti.i32:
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
        pair = np.ascontiguousarray(pair, dtype=np.int32).reshape(-1, 2)
        m = len(pair)
        if m:
            sl = np.zeros(m, np.int32) if sliding is None else np.ascontiguousarray(sliding, dtype=np.int32)
            missing = self._set_history(pair, np.ascontiguousarray(ft, dtype=np.float64),
                                        np.ascontiguousarray(bonded, dtype=np.int32), sl, m)
            if missing:
                raise EngineError(f"{missing} stored contacts are not neighbours in this configuration")
        fsw = np.zeros((self.n, 4))
        if wall_grain is not None and len(wall_grain):
            fsw[np.asarray(wall_grain), np.asarray(wall)] = wall_ft
        self.walls.fs.from_numpy(fsw)

    def restore_contacts(self, contacts: dict, wall_contacts: dict, bonded) -> None:
        """A stored frame's contact history: shear springs and bonds by grain pair, wall springs."""
        c, wc = contacts, wall_contacts
        self.set_history(c["pair"], c["ft"], bonded, wc["grain"], wc["wall"], wc["ft"], sliding=c["slipping"])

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


