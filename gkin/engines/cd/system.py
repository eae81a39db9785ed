"""The contact-dynamics system: its fields, one step (predict, detect, solve, finish), advance.

The method and its assumptions are stated in :mod:`gkin.engines.cd`; the rooms it is built from:
:mod:`~gkin.engines.cd.bodies`, :mod:`~gkin.engines.cd.detection`, :mod:`~gkin.engines.cd.nlgs`,
:mod:`~gkin.engines.cd.contacts`, with the named slots of :mod:`~gkin.engines.cd.parameters`.
"""

import numpy as np
import taichi as ti

from gkin.engines.cd.bodies import Bodies
from gkin.engines.cd.contacts import ContactRecord
from gkin.engines.cd.detection import Detection
from gkin.engines.cd.nlgs import NLGS
from gkin.engines.cd.parallel import ParallelNLGS
from gkin.engines.cd.parameters import (
    ATOMIC,
    DIAG,
    ERR_CONTACTS,
    ERR_OVERFLOW,
    ERR_THREADS,
    IST,
    PER_THREAD,
    PRM,
    SERIAL,
    WALL_SLOTS,
    decode_slot,
)
from gkin.engines.shared.broadphase import ACTIVE, BONDED, SLIDING, NeighbourList
from gkin.engines.shared.engine import EngineBase
from gkin.engines.shared.walls import FIXED, ISOTROPIC, SERVO, VELOCITY, wall_normal


@ti.data_oriented
class ContactDynamics(Bodies, Detection, NLGS, ParallelNLGS, ContactRecord, EngineBase):
    """One contact-dynamics system: grains, walls as bodies, neighbour list, contacts."""

    PRM, IST, DIAG = PRM, IST, DIAG
    CHUNK_STEPS = 500  # steps between two progress reports

    def __init__(self, grains, *, region, skin: float, alert: float, r_bounds=None, vmax=None, threads: int = 1):
        """Prefer ``ContactDynamics.create`` (same arguments), which reuses a released system of
        the same shape (``shape_key``)."""
        n = grains.n
        self.n = n
        self.threads = int(threads)
        self.kernel = self.kernel_for(n, self.threads)
        if self.kernel not in ("serial", "threads", "colours"):
            raise ValueError(f"CD kernel {self.kernel!r}: must be 'serial', 'threads' or 'colours'")
        self.parts = self.threads if self.kernel == "threads" else 1
        self.nb = n + 4
        self.vmax = self._vmax(grains, vmax)
        r_lo, r_hi = self._bounds(grains.radius, r_bounds)
        self.r_hi = r_hi
        fb = ti.FieldsBuilder()
        self._place_bodies(fb)  # each room places its own fields (bodies, contacts, nlgs, parallel)
        self._place_impulse_history(fb)
        self._place_walls(fb)
        # neighbour list: pairs whose circumscribed circles are within alert + skin
        # per pair: (r_n, r_t) of point slots 0 and 1 (warm start), then their sums over the window
        self.nl = NeighbourList(n, r_lo, r_hi, alert + skin, region, fb, history=8, parallel=self.kernel == "colours")
        self.skin = float(skin)
        self._place_contacts(fb)
        self._place_solver(fb)
        if self.kernel != "serial":
            self._lane_fields(fb)
        self.prm = PRM.field(float, fb)
        self.ist = IST.field(ti.i64, fb)
        self.diag = DIAG.field(float, fb)
        self._tree = fb.finalize()
        self._key = self.shape_key(
            grains, region=region, skin=skin, alert=alert, r_bounds=r_bounds, vmax=vmax, threads=self.threads
        )
        self._load(grains)

    _POOL: dict = {}  # see gkin.engines.shared.pool

    # Kernels (gkin.engines.cd.parallel): "serial" (one serialized launch for many steps),
    # "threads" (a CPU's threads: lanes of bands, persistent threads), "colours" (a GPU). The
    # threads kernel pays from the smallest Tab. II sample measured, 2000 grains, on 2 threads
    # (benchmarks/cd.py --threads 2: 1.13–1.17x disks, 1.22–1.30x polygons); below, a
    # multi-threaded run uses the serial kernel.
    PARALLEL_MIN_GRAINS = 2000
    THREADS_KERNEL, GPU_KERNEL = "threads", "colours"

    @staticmethod
    def _vmax(grains, vmax=None) -> int:
        nv = 0 if grains.n_vertices is None else int(np.max(grains.n_vertices))
        if vmax is not None and vmax < nv:
            raise ValueError(f"vmax = {vmax}: the grains have up to {nv} vertices")
        return max(3, nv if vmax is None else int(vmax))

    @classmethod
    def shape_key(
        cls, grains, *, region, skin: float, alert: float, r_bounds=None, vmax=None, threads: int = 1
    ) -> tuple:
        """What fixes the compiled kernels: grains, most vertices (``vmax``), radius bounds
        (``r_bounds``), skin, alert distance, region, threads and kernel; systems of other
        grains with the same bounds share them."""
        return (
            grains.n,
            cls._vmax(grains, vmax),
            *cls._bounds(grains.radius, r_bounds),
            float(skin),
            float(alert),
            tuple(map(float, region)),
            int(threads),
            cls.kernel_for(grains.n, int(threads)),
        )

    @classmethod
    def from_config(cls, cfg, grains, region) -> "ContactDynamics":
        """The system of a run: alert distance and radius bounds from the configured size range
        (fixed per configuration, so runs of one configuration share compiled kernels)."""
        s, c = cfg.sample, cfg.cd
        d_mean = 0.5 * (s.d_min + s.d_max)
        alert = c.alert * d_mean
        vmax = 1 if s.shape == "disk" else s.max_vertices
        sys = cls.create(
            grains,
            region=region,
            skin=cfg.time.skin * d_mean,
            alert=alert,
            r_bounds=(0.25 * s.d_min, 0.75 * s.d_max),
            vmax=vmax,
            threads=cfg.backend.threads,
        )
        sys.set_solver(
            dt=c.dt,
            theta=c.theta,
            restitution=c.restitution,
            alert=alert,
            tolerance=c.tolerance,
            max_iterations=c.max_iterations,
            check_every=c.check_every,
            order=c.sweep_order,
            average_steps=c.average_steps,
        )
        sys.set_friction(cfg.contact.friction)
        sys.set_walls(
            mass=c.wall_mass * float(np.sum(grains.mass)),
            mu=cfg.contact.wall_friction,
            thickness=s.thickness,
            max_speed=cfg.consolidation.max_wall_speed,
        )
        sys.set_gravity((0.0, 0.0))
        return sys

    @staticmethod
    def time_step(cfg) -> float:
        return cfg.cd.dt

    @ti.kernel
    def _reset(self):
        for b in range(self.nb):
            self.x[b] = ti.Vector([0.0, 0.0])
            self.v[b] = ti.Vector([0.0, 0.0])
            self.v0[b] = ti.Vector([0.0, 0.0])
            self.w[b] = 0.0
            self.w0[b] = 0.0
        for i in range(self.n):
            self.ang[i] = 0.0
            self.nl.x_ref[i] = ti.Vector([0.0, 0.0])
            for k in ti.static(range(4)):
                self.whist[i, k] = ti.Vector.zero(float, 4 * WALL_SLOTS)
        for i in range(self.n + 1):
            self.nl.start[i] = 0
            self.nl.old_start[i] = 0
        for k in range(self.nl.cap):
            self.nl.j[k] = 0
            self.nl.flags[k] = 0
            self.nl.fs[k] = 0.0
            self.nl.hist[k] = ti.Vector.zero(float, 8)
            self.nl.old_j[k] = 0
            self.nl.old_flags[k] = 0
            self.nl.old_fs[k] = 0.0
            self.nl.old_hist[k] = ti.Vector.zero(float, 8)
        for k in range(PRM.size):
            self.prm[k] = 0.0
        for k in range(IST.size):
            self.ist[k] = 0
        for k in range(DIAG.size):
            self.diag[k] = 0.0
        for k in range(4):
            self.nl.state[k] = 0
            self.mode[k] = 0
            self.target[k] = 0.0
            self.set_speed[k] = 0.0
            self.force[k] = 0.0
            self.force_sum[k] = 0.0
            self.n_wall_contacts[k] = 0

    def set_friction(self, mu: float, wall_mu: float | None = None) -> None:
        self.prm[PRM.MU] = mu
        if wall_mu is not None:
            self.prm[PRM.MU_W] = wall_mu

    def set_gap_correction(self, factor: float, max_interpenetration: float | None = None) -> None:
        """Signorini on the anticipated gap for interpenetrated contacts too: u_n⁺ ≥ −factor·g/h
        when g < 0 (1: an interpenetration is removed in one step; 0: it is only not made worse),
        and u_n⁺ ≥ −(g + s)/h: never deeper than ``max_interpenetration`` s (m) at the next
        detection."""
        self.prm[PRM.CORRECTION] = factor
        if max_interpenetration is not None:
            self.prm[PRM.MAX_PEN] = max_interpenetration

    # ------------------------------------------------------------------ the protocol's phases
    def begin_compaction(self, cfg) -> None:
        """Interpenetrations removed in one step; the compaction's looser tolerance."""
        self.set_gap_correction(1.0)
        if cfg.cd.compaction_tolerance > cfg.cd.tolerance:
            self.set_tolerance(cfg.cd.compaction_tolerance, min(200, cfg.cd.max_iterations))

    def isotropic_reached(self, mean_stress_error: float, unbalanced: float, cfg) -> bool:
        """Rigid grains: the mean wall stress (the mean over the check's averaging window) within
        the stated ``consolidation.tolerance`` of σ₀; the equilibrium phase then holds every
        wall at σ₀ and the sample static and at rest."""
        return mean_stress_error <= cfg.consolidation.tolerance

    def end_compaction(self, cfg) -> None:
        self.set_tolerance(cfg.cd.tolerance, cfg.cd.max_iterations)

    def begin_rest(self, cfg) -> None:
        """The tighter ``cd.rest_tolerance`` while a zeroed sample re-equilibrates: at the test's
        tolerance the residual impulses alone keep it moving (``gkin.core.config.ContactDynamics``)."""
        self.set_tolerance(min(cfg.cd.rest_tolerance, cfg.cd.tolerance), cfg.cd.max_iterations)

    def begin_compression(self, cfg) -> None:
        s = cfg.sample
        self.set_tolerance(cfg.cd.tolerance, cfg.cd.max_iterations)
        self.set_gap_correction(cfg.cd.gap_correction, cfg.cd.max_interpenetration * 0.5 * (s.d_min + s.d_max))

    # ------------------------------------------------------------------ the step
    @ti.func
    def predict(self):
        """Middle configuration and free velocities."""
        self.predict_walls()
        self.predict_bodies(0, self.nb)
        self.predict_servo()
        self.place_vertices(0, self.n)

    @ti.func
    def predict_walls(self):
        """The step's growth of the radii and the walls' prescribed velocities."""
        n = self.n
        if self.prm[PRM.GROW] > 0.0:
            sc = ti.min(self.prm[PRM.SCALE] * (1.0 + self.prm[PRM.GROW]), 1.0)
            self.prm[PRM.SCALE] = sc
            for i in range(n):
                self.radius[i] = sc * self.radius0[i]
            if sc >= 1.0:
                self.prm[PRM.GROW] = 0.0
        e = 0.0
        if self.mode[0] == ISOTROPIC:
            e = self.isotropic_rate()
        for k in ti.static(range(4)):
            nrm = wall_normal(k)
            if self.mode[k] == VELOCITY:
                self.v[n + k] = self.set_speed[k] * nrm
            elif self.mode[k] == FIXED:
                self.v[n + k] = ti.Vector([0.0, 0.0])
            elif self.mode[k] == ISOTROPIC:
                self.v[n + k] = 0.5 * e * self.shortened(k) * nrm
            self.force[k] = 0.0
            self.n_wall_contacts[k] = 0

    @ti.func
    def predict_bodies(self, lo, hi):
        """Bodies lo … hi − 1 (grains, then the walls): the step's start velocities kept, the
        middle configuration, gravity."""
        h = self.prm[PRM.DT]
        a = (1.0 - self.prm[PRM.THETA]) * h
        g = ti.Vector([self.prm[PRM.GX], self.prm[PRM.GY]])
        for b in range(lo, hi):
            self.v0[b] = self.v[b]
            self.w0[b] = self.w[b]
            self.x[b] = self.x[b] + (a * self.v[b])
            if b < self.n:
                self.ang[b] = self.ang[b] + (a * self.w[b])
                if self.im[b][0] > 0.0:
                    self.v[b] = self.v[b] + (h * g)

    @ti.func
    def predict_servo(self):
        """The pressure-controlled walls' free velocities."""
        h = self.prm[PRM.DT]
        n = self.n
        for k in ti.static(range(4)):
            if self.mode[k] == SERVO:
                nrm = wall_normal(k)
                f = self.target[k] * self.wall_length(k) * self.prm[PRM.THICK]
                # the speed cap acts on the velocity carried over (free flight), never on the
                # push of this step, which the contacts must balance in full
                u = ti.min(self.v[n + k].dot(nrm), self.prm[PRM.UMAX])
                self.v[n + k] = u * nrm + h * self.im[n + k] * (f * nrm)

    @ti.func
    def add_diag(self, k: ti.template(), val, mode: ti.template(), p):
        """Add to diagnostic k (PER_THREAD: to thread p's part, summed after the step)."""
        if ti.static(mode == PER_THREAD):
            self.dpart[p, k] = self.dpart[p, k] + val
        elif ti.static(mode == ATOMIC):
            ti.atomic_add(self.diag[k], val)
        else:
            self.diag[k] = self.diag[k] + val

    @ti.func
    def finish_contact(self, c, diag, window, mode: ti.template(), p):
        """Contact c after the solve: its impulses kept for the next step's warm start (and, in
        the averaging window, added to their sums); its wall's force; slipping or not."""
        h = self.prm[PRM.DT]
        nl = self.nl
        slip_min = 1e-6 * self.prm[PRM.ALERT] / h
        src = self.c_src[c]
        rn, rt = self.c_rn[c], self.c_rt[c]
        wall, owner, slot = decode_slot(src)
        if wall < 0:
            k = owner
            sl = 2 * slot
            nl.hist[k][sl] = rn
            nl.hist[k][sl + 1] = rt
            if window:
                nl.hist[k][4 + sl] = nl.hist[k][4 + sl] + rn
                nl.hist[k][5 + sl] = nl.hist[k][5 + sl] + rt
            if rn > 0.0 or self.c_flag[c] != 0:
                if ti.static(mode == ATOMIC):  # the pair's other point may be another thread's
                    ti.atomic_or(nl.flags[k], ACTIVE)
                else:
                    nl.flags[k] = nl.flags[k] | ACTIVE
        else:
            i, kw = owner, wall
            sl = 2 * slot
            self.whist[i, kw][sl] = rn
            self.whist[i, kw][sl + 1] = rt
            fs, cnt = 0.0, 0
            if window:
                self.whist[i, kw][2 * WALL_SLOTS + sl] = self.whist[i, kw][2 * WALL_SLOTS + sl] + rn
                self.whist[i, kw][2 * WALL_SLOTS + sl + 1] = self.whist[i, kw][2 * WALL_SLOTS + sl + 1] + rt
                fs = rn / h
            if rn > 0.0:
                cnt = 1
            if ti.static(mode == PER_THREAD):
                self.fpart[p, kw] = self.fpart[p, kw] + ti.Vector([rn / h, fs, cnt])
            elif ti.static(mode == ATOMIC):
                ti.atomic_add(self.force_sum[kw], fs)
                ti.atomic_add(self.force[kw], rn / h)
                ti.atomic_add(self.n_wall_contacts[kw], cnt)
            else:
                if window:
                    self.force_sum[kw] = self.force_sum[kw] + fs
                self.force[kw] = self.force[kw] + (rn / h)
                self.n_wall_contacts[kw] = self.n_wall_contacts[kw] + cnt
        if self.c_flag[c] != BONDED:
            self.c_flag[c] = 0
            if rn > 0.0 and ti.abs(rt) >= self.c_mu[c] * rn * (1.0 - 1e-9) and ti.abs(self.slip(c)) > slip_min:
                self.c_flag[c] = SLIDING
        if diag and rn > 0.0:
            self.add_diag(DIAG.SUMFN, rn / h, mode, p)
            self.add_diag(DIAG.NCONTACT, 1.0, mode, p)
            if self.c_flag[c] == SLIDING:
                self.add_diag(DIAG.SLIDING, 1.0, mode, p)

    @ti.func
    def finish_bodies(self, lo, hi, diag, window, mode: ti.template(), p):
        """Bodies lo … hi − 1 after the solve: q⁺ = q_m + θ h v⁺; their net force and kinetic
        energy for the diagnostics."""
        h = self.prm[PRM.DT]
        n = self.n
        a = self.prm[PRM.THETA] * h
        for b in range(lo, hi):
            v = self.v[b]
            if diag and b < n and self.im[b][0] > 0.0:
                # the net force on the grain, mean over the averaging window: m Δv / (K h)
                dv = v - self.v0[b]
                k_steps = 1.0
                if window:
                    dv = v - self.v_win[b]
                    k_steps = ti.cast(self.ist[IST.AVG_COUNT], float)
                self.add_diag(DIAG.UNBAL, dv.norm() / (k_steps * h * self.im[b][0]), mode, p)
                self.add_diag(DIAG.KE, 0.5 * v.dot(v) / self.im[b][0], mode, p)
                if self.ii[b] > 0.0:
                    self.add_diag(DIAG.KE, 0.5 * self.w[b] * self.w[b] / self.ii[b], mode, p)
            self.x[b] = self.x[b] + (a * v)
            if b < n:
                self.ang[b] = self.ang[b] + (a * self.w[b])

    @ti.func
    def finish(self, diag: ti.i32, window: ti.i32):
        """Keep the impulses for the next step's warm start (and, in the averaging window, add
        them to their sums); walls' forces; q⁺ = q_m + θ h v⁺."""
        m = ti.cast(self.ist[IST.NC], ti.i32)
        for c in range(m):
            self.finish_contact(c, diag, window, SERIAL, 0)
        self.finish_bodies(0, self.nb, diag, window, SERIAL, 0)

    @ti.func
    def step(self, diag: ti.i32, window: ti.i32):
        self.predict()
        self.detect()
        if self.ist[IST.ERROR] == 0:
            self.solve()
            if window:
                self.ist[IST.AVG_COUNT] = self.ist[IST.AVG_COUNT] + 1
            self.finish(diag, window)
            self.ist[IST.STEP] = self.ist[IST.STEP] + 1

    @ti.kernel
    def _advance_serial(self, nsteps: ti.i32, diag_last: ti.i32, window: ti.i32) -> ti.i32:
        """Up to ``nsteps`` steps, the last ``window`` of them averaged; stops early (returning
        the steps done) when the neighbour list must be rebuilt first: the rebuild is its own
        kernel (it compiles faster apart)."""
        done = 0
        ti.loop_config(serialize=True)
        for s in range(nsteps):
            if self.ist[IST.ERROR] == 0 and done == s:
                if self.needs_rebuild() == 0:
                    d = 0
                    if diag_last != 0 and s == nsteps - 1:
                        d = 1
                    if nsteps - s == window:
                        self.zero_window()
                    self.step(d, nsteps - s <= window)
                    done += 1
        return done

    ERRORS = {
        ERR_OVERFLOW: "neighbour list overflow: more than {self.nl.cap} pairs",
        ERR_CONTACTS: "more than {self.cap} contacts in one step",
        ERR_THREADS: "the {self.parts} solver threads did not meet at a barrier (Taichi ran fewer "
        "workers than backend.threads?)",
    }

    def _run(self, nsteps: int, diagnostics: bool) -> None:
        """``nsteps`` steps of the system's kernel, the list rebuilt between launches; the
        frame's mean forces over the last ``average_steps``."""
        left = nsteps
        window = min(self.average_steps, nsteps)
        self.ist[IST.AVG_COUNT] = 0
        advance = {"serial": self._advance_serial, "threads": self._advance_threads, "colours": self._advance_colours}[
            self.kernel
        ]
        while left > 0:
            left -= int(advance(left, int(diagnostics), window))
            self._check()
            if left > 0:
                self._rebuild()

    def _solver_diagnostics(self, d: np.ndarray) -> dict:
        """The solver's: sweeps (all steps, the last), residual, unconverged steps, candidates."""
        steps = max(d[DIAG.STEPS], 1.0)
        return {
            "iterations": int(self.ist[IST.ITER]),
            "residual": float(d[DIAG.RES]),
            "mean_iterations": float(d[DIAG.ITSUM] / steps),
            "unconverged_steps": int(d[DIAG.UNCONV]),
            "candidates": int(self.ist[IST.NC]),
        }
