"""Contact dynamics' bodies: the grains and the four walls, their masses, state and loading.

The N grains move in translation and rotation; each wall is a body too, moving along its
normal only (inverse mass along its axis, 0 across): *fixed*, *driven* at a prescribed inward
speed, *pressure-controlled* (mass m_w pushed by σ·L·t) or *isotropic* (the preparation's four
walls closing at one strain rate). Body b = N + k is wall k (:mod:`gkin.engines.shared.walls`).
"""

import numpy as np
import taichi as ti

from gkin.core.frame import GrainState, WallState
from gkin.engines.cd.narrowphase import edge_normal
from gkin.engines.cd.parameters import IST, PRM
from gkin.engines.shared import walls
from gkin.engines.shared.engine import BLOCKED, FREE, inverse
from gkin.engines.shared.walls import BOTTOM, FIXED, LEFT, RIGHT, SERVO, TOP, VELOCITY


class Bodies:
    """Mixin of :class:`gkin.engines.cd.ContactDynamics`: walls as bodies, state in and out."""

    def _place_bodies(self, fb) -> None:
        """The bodies' fields (grains, then the four walls as bodies n … n + 3): state, inverse
        masses, the grains' shapes (body-frame and lab-frame vertices, edge normals)."""
        n, nb = self.n, self.nb
        # what a Gauss–Seidel sweep touches, interleaved per body (one cache line)
        self.v = ti.Vector.field(2, float)
        self.w = ti.field(float)
        self.im = ti.Vector.field(2, float)  # inverse mass per direction (walls: along their axis)
        self.ii = ti.field(float)
        fb.dense(ti.i, nb).place(self.v, self.w, self.im, self.ii)
        self.x = ti.Vector.field(2, float)
        self.v0 = ti.Vector.field(2, float)
        self.w0 = ti.field(float)
        fb.dense(ti.i, nb).place(self.x, self.v0, self.w0)
        self.x_next = ti.Vector.field(2, float)  # the next middle configuration (list builds)
        self.v_win = ti.Vector.field(2, float)  # velocities at the start of the averaging window
        fb.dense(ti.i, nb).place(self.x_next, self.v_win)
        self.ang = ti.field(float)
        self.radius = ti.field(float)
        self.radius0 = ti.field(float)  # full size (radius = scale · radius0 while growing)
        self.nv = ti.field(ti.i32)
        fb.dense(ti.i, n).place(self.ang, self.radius, self.radius0, self.nv)
        self.vb = ti.Vector.field(2, float)  # body-frame vertices
        self.wv = ti.Vector.field(2, float)  # lab-frame vertices at the middle configuration
        self.wn = ti.Vector.field(2, float)  # and the outward unit normal of each edge (k → k+1)
        fb.dense(ti.ij, (n, self.vmax)).place(self.vb, self.wv, self.wn)

    def _place_walls(self, fb) -> None:
        """The walls' loading: mode, target, set speed, force and its sum over the averaging window,
        contacts."""
        self.mode = ti.field(ti.i32)
        self.target = ti.field(float)
        self.set_speed = ti.field(float)
        self.force = ti.field(float)
        self.force_sum = ti.field(float)  # Σ over the averaging window of the wall's force
        self.n_wall_contacts = ti.field(ti.i32)
        fb.dense(ti.i, 4).place(
            self.mode, self.target, self.set_speed, self.force, self.force_sum, self.n_wall_contacts
        )

    def _load(self, grains) -> None:
        n = self.n
        self.radius.from_numpy(np.asarray(grains.radius, dtype=np.float64))
        self.radius0.from_numpy(np.asarray(grains.radius, dtype=np.float64))
        im = inverse(grains.mass)
        ii = inverse(grains.inertia)
        self._im = np.zeros((self.nb, 2))
        self._im[:n] = im[:, None]
        self._ii = np.zeros(self.nb)
        self._ii[:n] = ii
        self.im.from_numpy(self._im)
        self.ii.from_numpy(self._ii)
        nv = np.zeros(n, np.int32) if grains.n_vertices is None else np.asarray(grains.n_vertices, np.int32)
        if grains.shape is not None:
            nv = np.where(np.asarray(grains.shape) == 0, 0, nv).astype(np.int32)
        self.nv.from_numpy(nv)
        vb = np.zeros((n, self.vmax, 2))
        if grains.vertices is not None:
            vb[:, : grains.vertices.shape[1]] = grains.vertices
        self.vb.from_numpy(vb)
        self._wall_mass = 0.0
        self.ist[IST.REBUILD] = 1
        self.ist[IST.MAXIT] = 1000
        self.ist[IST.CHECK] = 10
        self.prm[PRM.THETA] = 0.5
        self.prm[PRM.TOL] = 1e-4
        self.prm[PRM.THICK] = 1.0
        self.prm[PRM.UMAX] = 1e30
        self.prm[PRM.SCALE] = 1.0
        self.prm[PRM.CORRECTION] = 1.0
        self.prm[PRM.MAX_PEN] = 1e30
        self.average_steps = 1
        self._dt = 0.0
        self._released = False
        self._blocked = False

    def set_walls(self, *, mass: float, mu: float = 0.0, thickness: float = 1.0, max_speed: float = 1e30) -> None:
        """Mass of a pressure-controlled wall, grain–wall friction, thickness, and the largest
        inward speed a pressure-controlled wall reaches before it touches the sample."""
        self._wall_mass = float(mass)
        self.prm[PRM.MU_W], self.prm[PRM.THICK], self.prm[PRM.UMAX] = mu, thickness, max_speed
        for k in range(4):
            self._wall_inverse_mass(k)

    def set_compaction(self, strain_rate: float, outward_only: bool = False) -> None:
        """ε̇_max of the walls' ISOTROPIC mode, and whether they may only give way."""
        self.prm[PRM.ERATE], self.prm[PRM.OUTWARD] = strain_rate, float(outward_only)
        self.prm[PRM.P_ISO] = 0.0

    def _wall_inverse_mass(self, k: int) -> None:
        axis = walls.AXIS[k]
        self._im[self.n + k] = 0.0
        if int(self.mode[k]) == SERVO:
            if self._wall_mass <= 0:
                raise ValueError("a pressure-controlled wall needs set_walls(mass > 0)")
            self._im[self.n + k, axis] = 1.0 / self._wall_mass
        self.im.from_numpy(self._im)

    def set_wall(self, k: int, *, mode: int, pos=None, target=0.0, speed=0.0) -> None:
        """FIXED, VELOCITY (inward ``speed``) or SERVO: pressure-controlled at ``target`` (Pa)."""
        self.mode[k] = mode
        self.target[k] = target
        self.set_speed[k] = speed
        nrm = walls.normals()[k]
        if mode == VELOCITY:
            self.v[self.n + k] = speed * nrm
        elif mode == FIXED:
            self.v[self.n + k] = (0.0, 0.0)
        if pos is not None:
            axis = walls.AXIS[k]
            p = [0.0, 0.0]
            p[axis] = pos
            self.x[self.n + k] = p
        self._wall_inverse_mass(k)

    def set_wall_speeds(self, speeds) -> None:
        """Inward speeds of the four walls (a restart: pressure-controlled walls move on)."""
        v = self.v.to_numpy()
        nrm = walls.normals()
        v[self.n :] = np.asarray(speeds, dtype=np.float64)[:, None] * nrm
        self.v.from_numpy(v)

    def set_condition(self, condition: str) -> int:
        """Switch the rotation condition; 'bonded' bonds every contact carrying force now."""
        self._check_condition(condition)
        self._blocked = condition == "blocked"
        ii = self._ii.copy()
        if self._blocked:
            ii[: self.n] = 0.0
            self._zero_spin()
        self.ii.from_numpy(ii)
        self.ist[IST.CONDITION] = BLOCKED if self._blocked else FREE
        if condition == "bonded":
            return int(self._bond_contacts())
        return 0

    @ti.func
    def wall_point(self, k: ti.template()):
        return self.x[self.n + k]

    @ti.func
    def wall_length(self, k: ti.template()):
        n = self.n
        return walls.span(k, self.x[n + LEFT][0], self.x[n + RIGHT][0], self.x[n + BOTTOM][1], self.x[n + TOP][1])

    @ti.func
    def shortened(self, k: ti.template()):
        """The box length wall k shortens when it moves in (W for the lateral walls, H otherwise)."""
        n = self.n
        return walls.shortened(k, self.x[n + LEFT][0], self.x[n + RIGHT][0], self.x[n + BOTTOM][1], self.x[n + TOP][1])

    @ti.func
    def isotropic_rate(self):
        """Strain rate of the ISOTROPIC walls (compaction positive): ε̇ = ε̇_max (σ₀ − p̄)/σ₀
        clamped to ±ε̇_max, p̄ the mean wall stress of the previous steps (exponential average
        over ~20 steps: rigid grains make one step's impulses noisy); ½|ε̇| max(W, H) ≤ u_max."""
        p = 0.0
        for k in ti.static(range(4)):
            p += 0.25 * self.force[k] / (self.wall_length(k) * self.prm[PRM.THICK])
        self.prm[PRM.P_ISO] += 0.05 * (p - self.prm[PRM.P_ISO])
        emax = self.prm[PRM.ERATE]
        sig0 = self.target[0]
        e = emax * ti.min(ti.max((sig0 - self.prm[PRM.P_ISO]) / sig0, -1.0), 1.0)
        cap = 2.0 * self.prm[PRM.UMAX] / ti.max(self.shortened(LEFT), self.shortened(BOTTOM))
        e = ti.min(ti.max(e, -cap), cap)
        if self.prm[PRM.OUTWARD] != 0.0:
            e = ti.min(e, 0.0)
        return e

    @ti.func
    def place_vertices(self, lo, hi):
        """Lab-frame vertices of polygons lo … hi − 1 at their current positions and rotations,
        and their edges' outward normals."""
        for i in range(lo, hi):
            if self.nv[i] > 0:
                sc = self.prm[PRM.SCALE]
                c, s = sc * ti.cos(self.ang[i]), sc * ti.sin(self.ang[i])
                nv = self.nv[i]
                for k in range(nv):
                    p = self.vb[i, k]
                    self.wv[i, k] = self.x[i] + ti.Vector([c * p[0] - s * p[1], s * p[0] + c * p[1]])
                for k in range(nv):  # once a polygon, not once a pair
                    self.wn[i, k] = edge_normal(self.wv[i, k], self.wv[i, (k + 1) % nv])
                for k in range(nv, self.vmax):  # the slots past the last: vertex 0 (narrowphase)
                    self.wv[i, k] = self.wv[i, 0]

    @ti.kernel
    def _vertices_now(self):
        ti.loop_config(serialize=True)
        for _ in range(1):
            self.place_vertices(0, self.n)

    def set_state(self, position, velocity=None, spin=None, rotation=None) -> None:
        n = self.n
        x = self.x.to_numpy()
        v = self.v.to_numpy()
        w = self.w.to_numpy()
        x[:n] = position
        v[:n] = 0.0 if velocity is None else velocity
        w[:n] = 0.0 if spin is None else spin
        self.x.from_numpy(np.ascontiguousarray(x))
        self.v.from_numpy(np.ascontiguousarray(v))
        self.w.from_numpy(np.ascontiguousarray(w))
        self.ang.from_numpy(np.zeros(n) if rotation is None else np.ascontiguousarray(rotation, dtype=np.float64))
        self.ist[IST.REBUILD] = 1

    def set_fixed(self, mask) -> None:
        """Grains in ``mask`` become fixed (infinite mass and inertia; prescribed velocity)."""
        mask = np.asarray(mask, bool)
        self._im[: self.n][mask] = 0.0
        self._ii[: self.n][mask] = 0.0
        self.im.from_numpy(self._im)
        self.ii.from_numpy(self._ii)

    def state(self) -> GrainState:
        n = self.n
        return GrainState(
            position=self.x.to_numpy()[:n],
            velocity=self.v.to_numpy()[:n],
            spin=self.w.to_numpy()[:n],
            rotation=self.ang.to_numpy(),
        )

    def wall_positions(self) -> np.ndarray:
        xw = self.x.to_numpy()[self.n :]
        return np.array([xw[LEFT, 0], xw[RIGHT, 0], xw[BOTTOM, 1], xw[TOP, 1]])

    def wall_state(self) -> WallState:
        """Wall positions, inward speeds, and the normal force of the grains on each wall: the
        mean over the last advance's averaging window (``average_steps``)."""
        vw = self.v.to_numpy()[self.n :]
        nrm = walls.normals()
        count = int(self.ist[IST.AVG_COUNT])
        force = self.force_sum.to_numpy() / count if count else self.force.to_numpy()
        return WallState(
            position=self.wall_positions(),
            inward_speed=(vw * nrm).sum(axis=1),
            force=force,
            n_contacts=self.n_wall_contacts.to_numpy(),
        )
