"""Contact dynamics (Moreau–Jean, non-smooth) for rigid disks and convex polygons, as Taichi kernels.

Assumptions and method (Moreau 1994; Jean 1999; the scheme LMGC90 users know)
- Perfectly rigid grains: no contact stiffness, no overlap law. Bodies: the N grains (2
  translations, 1 rotation; mass, centroid and inertia of their own shape, see
  :mod:`gkin.engines.grains`) and the four walls (one translation along their normal each; a
  wall is *fixed*, *driven* at a prescribed velocity, or *pressure-controlled*: a body of mass
  m_w pushed by σ·L·t, the way LMGC90 and PFC users load a rigid sample). Grains with inverse
  mass 0 are fixed and move with their prescribed velocity.
- θ-method, θ = 1/2 by default. In one step of length h:
  1. middle configuration q_m = q⁻ + (1 − θ) h v⁻ (positions and orientations);
  2. free velocities v_free = v⁻ + h M⁻¹ F_ext (gravity, the wall pressures);
  3. detection at q_m: every pair whose gap g is below the *alert distance* becomes a contact
     α with normal n (from j to i), tangent t = ẑ × n and lever arms r = x_c − x (body);
     local velocity u_α = H_αᵀ v, u = (v_i + ω_i ẑ × r_i) − (v_j + ω_j ẑ × r_j) on (n, t);
  4. unknown impulses r_α = (r_n, r_t) over the step such that v⁺ = v_free + M⁻¹ Σ_α H_α r_α and,
     at each contact,
       - Signorini at velocity level on the anticipated gap: the next detection happens at
         q_m + h v⁺, where the gap is g + h u_n⁺ to first order, so
         u_n⁺ ≥ u_min ⊥ r_n ≥ 0 with u_min = −g/h if g > 0 (the contact may close, but not
         beyond contact, by the next detection; at the end of the step the gap is still
         ≥ (1 − θ) g ≥ 0), and u_min = max(e·max(−u_n⁻, 0), −β g/h) if g ≤ 0 (Newton restitution
         e, 0 by default; ``gap_correction`` β removes that fraction of an interpenetration per
         step: 0.1 by default, 1 while preparing). Without it (β = 0) the interpenetration left by
         the solver's tolerance drifts: measured 7e-3 d in 500 steps of a loaded 600-disk sample
         at tolerance 1.666e-4; with β = 0.1 the worst stays below 5e-4 d and 5 % of compression
         takes 2.6× the time of β = 0 and a quarter of that of β = 1 (more sweeps per step);
       - exact Coulomb friction: |r_t| ≤ μ r_n; |r_t| < μ r_n ⇒ u_t⁺ = 0; otherwise r_t = −μ r_n
         sign(u_t⁺) (the contact *slides*);
       - a bonded contact is bilateral: u_n⁺ = u_t⁺ = 0, r unbounded;
  5. q⁺ = q_m + θ h v⁺.
- Non-linear Gauss–Seidel: sweep the contacts, solving each local problem exactly with the others
  frozen. With W_αα = H_αᵀ M⁻¹ H_α (2×2; W_nt ≠ 0 for polygons) and u_loc = u − W_αα r_α the
  local velocity without α's own impulse: open if u_loc,n ≥ u_min; else sticking
  r = −W_αα⁻¹ (u_loc − (u_min, 0)) if it lies inside the cone; else sliding, r_t = −σ μ r_n with
  r_n = (u_min − u_loc,n)/(W_nn − σ μ W_nt), σ the sign of the slip. The body velocities are
  updated with each Δr at once, so W_αβ (α ≠ β) is never assembled.
  Convergence ("Quad" norm of LMGC90): every ``check_every`` sweeps, the sweep's relative impulse
  change ‖Δr‖/‖r‖ = sqrt(Σ_α |Δr_α|² / Σ_α |r_α|²) < ``tolerance``; at most ``max_iterations``
  sweeps. The impulses are warm-started from the previous step (per grain pair and point slot).
  Iterations and residual of each step, and the steps that did not converge, are reported.
  Sweep order: forward, backward, alternating (symmetric Gauss–Seidel) or a shuffled (strided)
  permutation; the result does not depend on it beyond the tolerance (tested).
- Forces reported: f = r̄ / h with r̄ the mean impulse over the last ``average_steps`` K steps
  of an advance (a frame's, or a consolidation check's): the wall forces and the contact forces
  are time averages, as a rigid contact's impulses fluctuate from step to step; a contact is
  stored when it is a candidate at the last step and r̄_n > 0 (or bonded). The unbalanced force
  of a grain is its momentum change over the same K steps over K h. A contact is *slipping*
  when |r_t| = μ r_n at the last step and it slips (|u_t⁺| > 1e-6 alert/h): rigid contacts can
  hold self-equilibrated tangential impulses at the Coulomb limit without slipping (a square
  resting on two corners). *Sliding* (at the Coulomb limit, the one meaning of both engines) is
  decided by the protocol from the stored forces (:func:`gkin.mechanics.at_coulomb_limit`).
- Rotation conditions: free; blocked (ω ≡ 0: infinite inertia); bonded (bilateral contacts at
  every contact carrying force when the condition starts).

Speed: one serialized kernel runs many steps (detection, NLGS and update): NLGS sweeps are
sequential by nature, and on a CPU a worker runs one run on one thread. There is no parallel
variant (no colouring, no Jacobi): ``threads`` > 1 or a GPU are refused for this engine.
"""


import numpy as np
import taichi as ti

from gkin.engines.broadphase import ACTIVE, BONDED, N_PAIRS, OVERFLOW, REBUILDS, SLIDING, NeighbourList
from gkin.engines.narrowphase import cross2, disk_disk, polygon_disk, polygon_polygon
from gkin.engines.pool import PooledSystem
from gkin.engines.walls import BOTTOM, FIXED, ISOTROPIC, LEFT, NORMALS, RIGHT, SERVO, TOP, VELOCITY, wall_normal

FREE, BLOCKED = 0, 1
SWEEP_ORDERS = ("forward", "backward", "alternating", "shuffled")

# float parameters
DT, THETA, GX, GY, MU, MU_W, RESTITUTION, ALERT, TOL, THICK, UMAX = range(11)
SCALE, GROW, CORRECTION, ERATE, OUTWARD, P_ISO, MAX_PEN = range(11, 18)
N_PRM = 24
# int state
CONDITION, REBUILD, ERROR, STEP, NC, ITER, ORDER, MAXIT, CHECK, AVG_COUNT = range(10)
# diagnostics: last step (residual, iterations) and sums over the steps of a chunk
D_UNBAL, D_SUMFN, D_NCONTACT, D_KE, D_SLIDING, D_RES, D_ITSUM, D_STEPS, D_UNCONV = range(9)

ERR_OVERFLOW, ERR_CONTACTS = 1, 2
WALL_SLOTS = 2  # contact points per grain and wall (a polygon's flat face: two)


@ti.func
def wall_normal_dyn(k):
    """Inward normal of wall k (LEFT, RIGHT, BOTTOM, TOP), k not known at compile time."""
    nrm = ti.Vector([0.0, -1.0])
    if k == LEFT:
        nrm = ti.Vector([1.0, 0.0])
    elif k == RIGHT:
        nrm = ti.Vector([-1.0, 0.0])
    elif k == BOTTOM:
        nrm = ti.Vector([0.0, 1.0])
    return nrm


@ti.data_oriented
class ContactDynamics(PooledSystem):
    """One contact-dynamics system: grains, walls as bodies, neighbour list, contacts."""

    def __init__(self, grains, *, region, skin: float, alert: float, r_bounds=None, vmax=None):
        """Prefer :meth:`create`, which reuses a released system of the same shape."""
        n = grains.n
        self.n = n
        self.nb = n + 4
        self.vmax = self._vmax(grains, vmax)
        r_lo, r_hi = self._bounds(grains.radius, r_bounds)
        fb = ti.FieldsBuilder()
        nb = self.nb
        # what a Gauss–Seidel sweep touches, interleaved per body (one cache line)
        self.v = ti.Vector.field(2, float)
        self.w = ti.field(float)
        self.im = ti.Vector.field(2, float)  # inverse mass per direction (walls: along their axis)
        self.ii = ti.field(float)
        fb.dense(ti.i, nb).place(self.v, self.w, self.im, self.ii)
        self.x = ti.Vector.field(2, float)
        self.v0 = ti.Vector.field(2, float)
        self.f_ext = ti.Vector.field(2, float)
        self.w0 = ti.field(float)
        fb.dense(ti.i, nb).place(self.x, self.v0, self.f_ext, self.w0)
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
        fb.dense(ti.ij, (n, self.vmax)).place(self.vb, self.wv)
        # wall impulses per point slot: (r_n, r_t) × 2 for the warm start, then their sums over the
        # averaging window
        self.whist = ti.Vector.field(4 * WALL_SLOTS, float)
        fb.dense(ti.ij, (n, 4)).place(self.whist)
        # walls
        self.mode = ti.field(ti.i32)
        self.target = ti.field(float)
        self.set_speed = ti.field(float)
        self.force = ti.field(float)
        self.force_sum = ti.field(float)  # Σ over the averaging window of the wall's force
        self.n_wall_contacts = ti.field(ti.i32)
        fb.dense(ti.i, 4).place(self.mode, self.target, self.set_speed, self.force, self.force_sum,
                                self.n_wall_contacts)
        # neighbour list: pairs whose circumscribed circles are within alert + skin
        # per pair: (r_n, r_t) of point slots 0 and 1 (warm start), then their sums over the window
        self.nl = NeighbourList(n, r_lo, r_hi, alert + skin, region, fb, history=8)
        self.skin = float(skin)
        # contacts of the current step
        self.cap = 6 * n + 8 * 4 + 64
        cap = self.cap
        # what the local solver reads and writes, interleaved per contact
        self.c_a = ti.field(ti.i32)
        self.c_b = ti.field(ti.i32)
        self.c_n = ti.Vector.field(2, float)
        self.c_ra = ti.Vector.field(2, float)
        self.c_rb = ti.Vector.field(2, float)
        self.c_umin = ti.field(float)
        self.c_mu = ti.field(float)
        self.c_wnn = ti.field(float)
        self.c_wnt = ti.field(float)
        self.c_wtt = ti.field(float)
        self.c_rn = ti.field(float)
        self.c_rt = ti.field(float)
        self.c_flag = ti.field(ti.i32)
        fb.dense(ti.i, cap).place(self.c_a, self.c_b, self.c_n, self.c_ra, self.c_rb, self.c_umin, self.c_mu,
                                  self.c_wnn, self.c_wnt, self.c_wtt, self.c_rn, self.c_rt, self.c_flag)
        self.c_src = ti.field(ti.i32)
        self.c_p = ti.Vector.field(2, float)
        self.c_g = ti.field(float)
        fb.dense(ti.i, cap).place(self.c_src, self.c_p, self.c_g)
        self.prm = ti.field(float)
        fb.dense(ti.i, N_PRM).place(self.prm)
        self.ist = ti.field(ti.i64)
        fb.dense(ti.i, 16).place(self.ist)
        self.diag = ti.field(float)
        fb.dense(ti.i, 16).place(self.diag)
        self._tree = fb.finalize()
        self._key = self.shape_key(grains, region, skin, alert, r_bounds, vmax)
        self._load(grains)

    _POOL: dict = {}  # see gkin.engines.pool

    @staticmethod
    def _vmax(grains, vmax=None) -> int:
        nv = 0 if grains.n_vertices is None else int(np.max(grains.n_vertices))
        if vmax is not None and vmax < nv:
            raise ValueError(f"vmax = {vmax}: the grains have up to {nv} vertices")
        return max(3, nv if vmax is None else int(vmax))

    @classmethod
    def shape_key(cls, grains, region, skin, alert, r_bounds=None, vmax=None) -> tuple:
        return (grains.n, cls._vmax(grains, vmax), *cls._bounds(grains.radius, r_bounds), float(skin),
                float(alert), tuple(map(float, region)))

    @classmethod
    def create(cls, grains, *, region, skin: float, alert: float, r_bounds=None, vmax=None) -> "ContactDynamics":
        """A system for these grains; ``r_bounds`` (radius range) and ``vmax`` (most vertices)
        fix the compile-time shape, so systems of other grains with the same bounds share it."""
        key = cls.shape_key(grains, region, skin, alert, r_bounds, vmax)
        sys = cls._idle(key)
        if sys is not None:
            sys._reset()
            sys._load(grains)
            return sys
        return cls(grains, region=region, skin=skin, alert=alert, r_bounds=r_bounds, vmax=vmax)

    def _load(self, grains) -> None:
        n = self.n
        self.radius.from_numpy(np.asarray(grains.radius, dtype=np.float64))
        self.radius0.from_numpy(np.asarray(grains.radius, dtype=np.float64))
        m = np.asarray(grains.mass, dtype=np.float64)
        im = np.where(m > 0, 1.0 / np.where(m > 0, m, 1.0), 0.0)
        inert = np.asarray(grains.inertia, dtype=np.float64)
        ii = np.where(inert > 0, 1.0 / np.where(inert > 0, inert, 1.0), 0.0)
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
        self.ist[REBUILD] = 1
        self.ist[MAXIT] = 1000
        self.ist[CHECK] = 10
        self.prm[THETA] = 0.5
        self.prm[TOL] = 1e-4
        self.prm[THICK] = 1.0
        self.prm[UMAX] = 1e30
        self.prm[SCALE] = 1.0
        self.prm[CORRECTION] = 1.0
        self.prm[MAX_PEN] = 1e30
        self.average_steps = 1
        self._dt = 0.0
        self._released = False
        self._blocked = False

    @ti.kernel
    def _reset(self):
        for b in range(self.nb):
            self.x[b] = ti.Vector([0.0, 0.0])
            self.v[b] = ti.Vector([0.0, 0.0])
            self.v0[b] = ti.Vector([0.0, 0.0])
            self.f_ext[b] = ti.Vector([0.0, 0.0])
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
        for k in range(N_PRM):
            self.prm[k] = 0.0
        for k in range(16):
            self.ist[k] = 0
            self.diag[k] = 0.0
        for k in range(4):
            self.nl.state[k] = 0
            self.mode[k] = 0
            self.target[k] = 0.0
            self.set_speed[k] = 0.0
            self.force[k] = 0.0
            self.force_sum[k] = 0.0
            self.n_wall_contacts[k] = 0

    # ------------------------------------------------------------------ parameters
    def set_solver(self, *, dt: float, theta: float = 0.5, restitution: float = 0.0, alert: float,
                   tolerance: float = 1e-4, max_iterations: int = 1000, check_every: int = 10,
                   order: str = "forward", average_steps: int = 1) -> None:
        """``average_steps`` K: the wall forces and contact forces reported after an advance are the
        means over its last K steps (1: the last step's impulses over h)."""
        self.dt = dt
        self.average_steps = max(1, int(average_steps))
        self.prm[THETA], self.prm[RESTITUTION], self.prm[ALERT] = theta, restitution, alert
        self.prm[TOL] = tolerance
        self.ist[MAXIT], self.ist[CHECK] = int(max_iterations), int(check_every)
        self.ist[ORDER] = SWEEP_ORDERS.index(order)

    def set_tolerance(self, tolerance: float, max_iterations: int | None = None) -> None:
        self.prm[TOL] = tolerance
        if max_iterations is not None:
            self.ist[MAXIT] = int(max_iterations)

    def set_friction(self, mu: float, wall_mu: float | None = None) -> None:
        self.prm[MU] = mu
        if wall_mu is not None:
            self.prm[MU_W] = wall_mu

    def set_walls(self, *, mass: float, mu: float = 0.0, thickness: float = 1.0, max_speed: float = 1e30) -> None:
        """Mass of a pressure-controlled wall, grain–wall friction, thickness, and the largest
        inward speed a pressure-controlled wall reaches before it touches the sample."""
        self._wall_mass = float(mass)
        self.prm[MU_W], self.prm[THICK], self.prm[UMAX] = mu, thickness, max_speed
        for k in range(4):
            self._wall_inverse_mass(k)

    def set_compaction(self, strain_rate: float, outward_only: bool = False) -> None:
        """ε̇_max of the walls' ISOTROPIC mode, and whether they may only give way."""
        self.prm[ERATE], self.prm[OUTWARD] = strain_rate, float(outward_only)
        self.prm[P_ISO] = 0.0

    def set_gap_correction(self, factor: float, max_interpenetration: float | None = None) -> None:
        """Signorini on the anticipated gap for interpenetrated contacts too: u_n⁺ ≥ −factor·g/h
        when g < 0 (1: an interpenetration is removed in one step; 0: it is only not made worse),
        and u_n⁺ ≥ −(g + s)/h: never deeper than ``max_interpenetration`` s (m) at the next
        detection."""
        self.prm[CORRECTION] = factor
        if max_interpenetration is not None:
            self.prm[MAX_PEN] = max_interpenetration

    def set_growth(self, scale: float, rate: float = 0.0) -> None:
        """Every grain becomes ``scale`` × its full size (about its centroid); it then grows at
        Ṙ/R = ``rate`` (1/s) a step until full size (0: no growth)."""
        self.prm[SCALE] = scale
        self.prm[GROW] = rate * self._dt
        self._apply_scale()

    @property
    def scale(self) -> float:
        return float(self.prm[SCALE])

    @ti.kernel
    def _apply_scale(self):
        for i in range(self.n):
            self.radius[i] = self.prm[SCALE] * self.radius0[i]

    def _wall_inverse_mass(self, k: int) -> None:
        axis = 0 if k in (LEFT, RIGHT) else 1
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
        nrm = np.array(NORMALS)[k]
        if mode == VELOCITY:
            self.v[self.n + k] = speed * nrm
        elif mode == FIXED:
            self.v[self.n + k] = (0.0, 0.0)
        if pos is not None:
            axis = 0 if k in (LEFT, RIGHT) else 1
            p = [0.0, 0.0]
            p[axis] = pos
            self.x[self.n + k] = p
        self._wall_inverse_mass(k)

    def set_wall_speeds(self, speeds) -> None:
        """Inward speeds of the four walls (a restart: pressure-controlled walls move on)."""
        v = self.v.to_numpy()
        nrm = np.array(NORMALS)
        v[self.n:] = np.asarray(speeds, dtype=np.float64)[:, None] * nrm
        self.v.from_numpy(v)

    @property
    def dt(self) -> float:
        return self._dt

    @dt.setter
    def dt(self, value: float) -> None:
        self._dt = float(value)
        self.prm[DT] = value

    def set_gravity(self, g) -> None:
        self.prm[GX], self.prm[GY] = g

    def set_condition(self, condition: str) -> int:
        """Switch the rotation condition; 'bonded' bonds every contact carrying force now."""
        self._blocked = condition == "blocked"
        ii = self._ii.copy()
        if self._blocked:
            ii[: self.n] = 0.0
            self._zero_spin()
        self.ii.from_numpy(ii)
        self.ist[CONDITION] = BLOCKED if self._blocked else FREE
        if condition == "bonded":
            return int(self._bond_contacts())
        return 0

    @property
    def step_count(self) -> int:
        return int(self.ist[STEP])

    @step_count.setter
    def step_count(self, value: int) -> None:
        self.ist[STEP] = value

    # ------------------------------------------------------------------ the step
    @ti.func
    def wall_point(self, k: ti.template()):
        return self.x[self.n + k]

    @ti.func
    def wall_length(self, k: ti.template()):
        n = self.n
        out = 0.0
        if ti.static(k == LEFT or k == RIGHT):
            out = self.x[n + TOP][1] - self.x[n + BOTTOM][1]
        else:
            out = self.x[n + RIGHT][0] - self.x[n + LEFT][0]
        return out

    @ti.func
    def shortened(self, k: ti.template()):
        """The box length wall k shortens when it moves in (W for the lateral walls, H otherwise)."""
        n = self.n
        out = 0.0
        if ti.static(k == LEFT or k == RIGHT):
            out = self.x[n + RIGHT][0] - self.x[n + LEFT][0]
        else:
            out = self.x[n + TOP][1] - self.x[n + BOTTOM][1]
        return out

    @ti.func
    def isotropic_rate(self):
        """Strain rate of the ISOTROPIC walls (compaction positive): ε̇ = ε̇_max (σ₀ − p̄)/σ₀
        clamped to ±ε̇_max, p̄ the mean wall stress of the previous steps (exponential average
        over ~20 steps: rigid grains make one step's impulses noisy); ½|ε̇| max(W, H) ≤ u_max."""
        p = 0.0
        for k in ti.static(range(4)):
            p += 0.25 * self.force[k] / (self.wall_length(k) * self.prm[THICK])
        self.prm[P_ISO] += 0.05 * (p - self.prm[P_ISO])
        emax = self.prm[ERATE]
        sig0 = self.target[0]
        e = emax * ti.min(ti.max((sig0 - self.prm[P_ISO]) / sig0, -1.0), 1.0)
        cap = 2.0 * self.prm[UMAX] / ti.max(self.shortened(LEFT), self.shortened(BOTTOM))
        e = ti.min(ti.max(e, -cap), cap)
        if self.prm[OUTWARD] != 0.0:
            e = ti.min(e, 0.0)
        return e

    @ti.func
    def predict(self):
        """Middle configuration and free velocities."""
        h = self.prm[DT]
        a = (1.0 - self.prm[THETA]) * h
        g = ti.Vector([self.prm[GX], self.prm[GY]])
        n = self.n
        if self.prm[GROW] > 0.0:
            sc = ti.min(self.prm[SCALE] * (1.0 + self.prm[GROW]), 1.0)
            self.prm[SCALE] = sc
            for i in range(n):
                self.radius[i] = sc * self.radius0[i]
            if sc >= 1.0:
                self.prm[GROW] = 0.0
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
        for b in range(self.nb):
            self.v0[b] = self.v[b]
            self.w0[b] = self.w[b]
            self.x[b] += a * self.v[b]
        for i in range(n):
            self.ang[i] += a * self.w[i]
            if self.im[i][0] > 0.0:
                self.v[i] += h * (g + self.im[i] * self.f_ext[i])
        for k in ti.static(range(4)):
            if self.mode[k] == SERVO:
                nrm = wall_normal(k)
                f = self.target[k] * self.wall_length(k) * self.prm[THICK]
                # the speed cap acts on the velocity carried over (free flight), never on the
                # push of this step, which the contacts must balance in full
                u = ti.min(self.v[n + k].dot(nrm), self.prm[UMAX])
                self.v[n + k] = u * nrm + h * self.im[n + k] * (f * nrm)
        self.place_vertices()

    @ti.func
    def place_vertices(self):
        """Lab-frame vertices of the polygons at the current positions and rotations."""
        for i in range(self.n):
            if self.nv[i] > 0:
                sc = self.prm[SCALE]
                c, s = sc * ti.cos(self.ang[i]), sc * ti.sin(self.ang[i])
                for k in range(self.nv[i]):
                    p = self.vb[i, k]
                    self.wv[i, k] = self.x[i] + ti.Vector([c * p[0] - s * p[1], s * p[0] + c * p[1]])

    @ti.func
    def add_contact(self, a, b, nrm, p, g, src, rn, rt, mu, bonded):
        """Append contact (a, b) to this step's list, warm-started with (rn, rt)."""
        c = ti.cast(self.ist[NC], ti.i32)
        if c >= self.cap:
            self.ist[ERROR] = ERR_CONTACTS
        else:
            self.ist[NC] += 1
            tng = ti.Vector([-nrm[1], nrm[0]])
            ra = p - self.x[a]
            rb = p - self.x[b]
            ima, imb = self.im[a], self.im[b]
            iia, iib = self.ii[a], self.ii[b]
            an, at = cross2(ra, nrm), cross2(ra, tng)
            bn, bt = cross2(rb, nrm), cross2(rb, tng)
            self.c_wnn[c] = nrm.dot((ima + imb) * nrm) + iia * an * an + iib * bn * bn
            self.c_wnt[c] = nrm.dot((ima + imb) * tng) + iia * an * at + iib * bn * bt
            self.c_wtt[c] = tng.dot((ima + imb) * tng) + iia * at * at + iib * bt * bt
            un0 = (self.v0[a] - self.v0[b]).dot(nrm) + self.w0[a] * an - self.w0[b] * bn
            umin = 0.0
            if not bonded:
                h = self.prm[DT]
                if g > 0.0:  # the gap at the next detection, g + h u_n⁺, may close but not go below 0
                    umin = -g / h
                else:
                    # restitution; a fraction β of the interpenetration removed; never deeper than MAX_PEN
                    umin = ti.max(self.prm[RESTITUTION] * ti.max(-un0, 0.0), -self.prm[CORRECTION] * g / h,
                                  -(g + self.prm[MAX_PEN]) / h)
            self.c_a[c], self.c_b[c], self.c_src[c] = a, b, src
            self.c_flag[c] = bonded
            self.c_n[c], self.c_ra[c], self.c_rb[c], self.c_p[c] = nrm, ra, rb, p
            self.c_g[c], self.c_umin[c], self.c_mu[c] = g, umin, mu
            r_n, r_t = rn, rt
            if not bonded and rn < 0.0:
                r_n, r_t = 0.0, 0.0
            self.c_rn[c], self.c_rt[c] = r_n, r_t
            imp = r_n * nrm + r_t * tng
            self.v[a] += ima * imp
            self.w[a] += iia * cross2(ra, imp)
            self.v[b] -= imb * imp
            self.w[b] -= iib * cross2(rb, imp)

    @ti.func
    def narrow_phase(self, i, j):
        """Narrow phase of grains i, j: (number of points 0–2, normal j → i, points, gaps)
        (:mod:`gkin.engines.narrowphase`)."""
        xi, ri, nvi = self.x[i], self.radius[i], self.nv[i]
        xj, rj, nvj = self.x[j], self.radius[j], self.nv[j]
        cnt = 1
        nrm = ti.Vector([1.0, 0.0])
        p0 = xi
        p1 = xi
        g0, g1 = 1e300, 1e300
        if nvi == 0 and nvj == 0:
            nrm, p0, g0 = disk_disk(xi, ri, xj, rj)
        elif nvi == 0 or nvj == 0:
            pg, dk, sgn = j, i, 1.0
            if nvi != 0:
                pg, dk, sgn = i, j, -1.0
            m, p0, g0 = polygon_disk(self.wv, pg, self.nv[pg], self.x[dk], self.radius[dk])
            nrm = sgn * m
        else:
            cnt, nrm, p0, p1, g0, g1 = polygon_polygon(self.wv, i, nvi, j, nvj, ri + rj)
        return cnt, nrm, p0, p1, g0, g1

    @ti.func
    def wall_geometry(self, i, kw):
        """Grain i against wall kw: (number of points, normal, points, gaps); a polygon's two
        vertices nearest the wall, in vertex order."""
        nrm = wall_normal_dyn(kw)
        wp = self.x[self.n + kw]
        xi, ri, nvi = self.x[i], self.radius[i], self.nv[i]
        cnt = 1
        g0 = (xi - wp).dot(nrm) - ri
        p0 = xi - (ri + 0.5 * g0) * nrm
        p1 = p0
        g1 = 1e300
        if nvi > 0:
            cnt = 2
            m1, m2 = 0, 0
            g0 = 1e300
            for m in range(nvi):
                gm = (self.wv[i, m] - wp).dot(nrm)
                if gm < g0:
                    m2, g1 = m1, g0
                    m1, g0 = m, gm
                elif gm < g1:
                    m2, g1 = m, gm
            if m2 < m1:
                m1, m2 = m2, m1
                g0, g1 = g1, g0
            p0 = self.wv[i, m1] - 0.5 * g0 * nrm
            p1 = self.wv[i, m2] - 0.5 * g1 * nrm
        return cnt, nrm, p0, p1, g0, g1

    @ti.func
    def detect(self):
        n = self.n
        alert = self.prm[ALERT]
        mu = self.prm[MU]
        mu_w = self.prm[MU_W]
        self.ist[NC] = 0
        nl = self.nl
        for i in range(n):
            for k in range(nl.start[i], nl.start[i + 1]):
                j = nl.j[k]
                old = nl.hist[k]
                for q in ti.static(range(4)):  # the warm start is taken; the window's sums stay
                    nl.hist[k][q] = 0.0
                bonded = nl.flags[k] & BONDED
                nl.flags[k] = bonded
                d = self.x[i] - self.x[j]
                reach = self.radius[i] + self.radius[j] + alert
                if d.dot(d) <= reach * reach or bonded:
                    lim = alert
                    if bonded:
                        lim = 1e300
                    cnt, nrm, p0, p1, g0, g1 = self.narrow_phase(i, j)
                    for s in range(cnt):
                        p, g, rn, rt = p0, g0, old[0], old[1]
                        if s == 1:
                            p, g, rn, rt = p1, g1, old[2], old[3]
                        if g <= lim:
                            self.add_contact(i, j, nrm, p, g, 2 * k + s, rn, rt, mu, bonded)
        for q in range(4 * n):
            i = q // 4
            kw = q % 4
            old = self.whist[i, kw]
            for s4 in ti.static(range(2 * WALL_SLOTS)):
                self.whist[i, kw][s4] = 0.0
            gc = (self.x[i] - self.x[n + kw]).dot(wall_normal_dyn(kw)) - self.radius[i]
            if gc <= alert:
                cnt, nrm, p0, p1, g0, g1 = self.wall_geometry(i, kw)
                for s in range(cnt):
                    p, g, rn, rt = p0, g0, old[0], old[1]
                    if s == 1:
                        p, g, rn, rt = p1, g1, old[2], old[3]
                    if g <= alert:
                        self.add_contact(i, n + kw, nrm, p, g, -1 - q * WALL_SLOTS - s, rn, rt, mu_w, 0)

    @ti.func
    def local_solve(self, c):
        """Solve contact c exactly with the others frozen; returns |Δr|², |r|²."""
        a, b = self.c_a[c], self.c_b[c]
        nrm = self.c_n[c]
        tng = ti.Vector([-nrm[1], nrm[0]])
        ra, rb = self.c_ra[c], self.c_rb[c]
        dv = self.v[a] - self.v[b]
        un = dv.dot(nrm) + self.w[a] * cross2(ra, nrm) - self.w[b] * cross2(rb, nrm)
        ut = dv.dot(tng) + self.w[a] * cross2(ra, tng) - self.w[b] * cross2(rb, tng)
        wnn, wnt, wtt = self.c_wnn[c], self.c_wnt[c], self.c_wtt[c]
        rn0, rt0 = self.c_rn[c], self.c_rt[c]
        fn = un - (wnn * rn0 + wnt * rt0) - self.c_umin[c]  # free local velocity, shifted
        ft = ut - (wnt * rn0 + wtt * rt0)
        det = wnn * wtt - wnt * wnt
        rn, rt = 0.0, 0.0
        if self.c_flag[c] != 0:  # bonded: bilateral
            rn = -(wtt * fn - wnt * ft) / det
            rt = -(wnn * ft - wnt * fn) / det
        elif fn < 0.0:
            mu = self.c_mu[c]
            sn = -(wtt * fn - wnt * ft) / det  # sticking
            st = -(wnn * ft - wnt * fn) / det
            if sn >= 0.0 and ti.abs(st) <= mu * sn:
                rn, rt = sn, st
            else:
                sig = 1.0  # r_t = -sig mu r_n: sig = sign of the slip
                if st > 0.0:
                    sig = -1.0
                den = wnn - sig * mu * wnt
                if den > 0.0:
                    rn = -fn / den
                    rt = -sig * mu * rn
        drn, drt = rn - rn0, rt - rt0
        imp = drn * nrm + drt * tng
        self.v[a] += self.im[a] * imp
        self.w[a] += self.ii[a] * cross2(ra, imp)
        self.v[b] -= self.im[b] * imp
        self.w[b] -= self.ii[b] * cross2(rb, imp)
        self.c_rn[c], self.c_rt[c] = rn, rt
        return drn * drn + drt * drt, rn * rn + rt * rt

    @ti.func
    def slip(self, c):
        """Tangential relative velocity u_t at contact c, from the current velocities."""
        a, b = self.c_a[c], self.c_b[c]
        tng = ti.Vector([-self.c_n[c][1], self.c_n[c][0]])
        return (self.v[a] - self.v[b]).dot(tng) + self.w[a] * cross2(self.c_ra[c], tng) \
            - self.w[b] * cross2(self.c_rb[c], tng)

    @ti.func
    def solve(self):
        """Non-linear Gauss–Seidel to the tolerance (or max_iterations sweeps)."""
        m = ti.cast(self.ist[NC], ti.i32)
        maxit = ti.cast(self.ist[MAXIT], ti.i32)
        check = ti.cast(self.ist[CHECK], ti.i32)
        order = self.ist[ORDER]
        tol = self.prm[TOL]
        stride = 1
        if order == 3 and m > 2:  # a stride coprime with m: a permutation of the contacts
            stride = ti.cast(0.618 * m, ti.i32) + 1
            while True:
                a, bb = stride, m
                while bb != 0:
                    a, bb = bb, a % bb
                if a == 1:
                    break
                stride += 1
        it = 0
        res = 0.0
        done = m == 0
        while not done:
            sd, sr = 0.0, 0.0
            backward = order == 1 or (order == 2 and it % 2 == 1)
            for s in range(m):
                c = s
                if backward:
                    c = m - 1 - s
                elif order == 3:
                    c = ti.cast((ti.cast(s, ti.i64) * stride) % m, ti.i32)
                d2, r2 = self.local_solve(c)
                sd += d2
                sr += r2
            it += 1
            if it % check == 0 or it >= maxit:
                res = 0.0
                if sr > 0.0:
                    res = ti.sqrt(sd / sr)
                if res < tol or it >= maxit:
                    done = True
        self.ist[ITER] = it
        self.diag[D_RES] = res
        self.diag[D_ITSUM] += it
        self.diag[D_STEPS] += 1
        if it >= maxit and res >= tol:
            self.diag[D_UNCONV] += 1

    @ti.func
    def zero_window(self):
        """Start the averaging window: the sums of impulses and wall forces back to zero."""
        for k in range(self.nl.state[N_PAIRS]):
            for q in ti.static(range(4, 8)):
                self.nl.hist[k][q] = 0.0
        for i in range(self.n):
            for kw in ti.static(range(4)):
                for q in ti.static(range(2 * WALL_SLOTS, 4 * WALL_SLOTS)):
                    self.whist[i, kw][q] = 0.0
        for kw in ti.static(range(4)):
            self.force_sum[kw] = 0.0
        for b in range(self.nb):
            self.v_win[b] = self.v[b]
        self.ist[AVG_COUNT] = 0

    @ti.func
    def finish(self, diag: ti.i32, window: ti.i32):
        """Keep the impulses for the next step's warm start (and, in the averaging window, add
        them to their sums); walls' forces; q⁺ = q_m + θ h v⁺."""
        h = self.prm[DT]
        n = self.n
        nl = self.nl
        m = ti.cast(self.ist[NC], ti.i32)
        slip_min = 1e-6 * self.prm[ALERT] / h
        for c in range(m):
            src = self.c_src[c]
            rn, rt = self.c_rn[c], self.c_rt[c]
            if src >= 0:
                k = src // 2
                sl = 2 * (src % 2)
                nl.hist[k][sl] = rn
                nl.hist[k][sl + 1] = rt
                if window:
                    nl.hist[k][4 + sl] += rn
                    nl.hist[k][5 + sl] += rt
                if rn > 0.0 or self.c_flag[c] != 0:
                    nl.flags[k] |= ACTIVE
            else:
                q = -1 - src
                i = q // (4 * WALL_SLOTS)
                kw = (q // WALL_SLOTS) % 4
                sl = 2 * (q % WALL_SLOTS)
                self.whist[i, kw][sl] = rn
                self.whist[i, kw][sl + 1] = rt
                if window:
                    self.whist[i, kw][2 * WALL_SLOTS + sl] += rn
                    self.whist[i, kw][2 * WALL_SLOTS + sl + 1] += rt
                    self.force_sum[kw] += rn / h
                self.force[kw] += rn / h
                if rn > 0.0:
                    self.n_wall_contacts[kw] += 1
            if self.c_flag[c] != BONDED:
                self.c_flag[c] = 0
                if rn > 0.0 and ti.abs(rt) >= self.c_mu[c] * rn * (1.0 - 1e-9) and \
                        ti.abs(self.slip(c)) > slip_min:
                    self.c_flag[c] = SLIDING
            if diag and rn > 0.0:
                self.diag[D_SUMFN] += rn / h
                self.diag[D_NCONTACT] += 1
                if self.c_flag[c] == SLIDING:
                    self.diag[D_SLIDING] += 1
        a = self.prm[THETA] * h
        for b in range(self.nb):
            v = self.v[b]
            if diag and b < n and self.im[b][0] > 0.0:
                # the net force on the grain, mean over the averaging window: m Δv / (K h)
                dv = v - self.v0[b]
                k_steps = 1.0
                if window:
                    dv = v - self.v_win[b]
                    k_steps = ti.cast(self.ist[AVG_COUNT], float)
                self.diag[D_UNBAL] += dv.norm() / (k_steps * h * self.im[b][0])
                self.diag[D_KE] += 0.5 * v.dot(v) / self.im[b][0]
                if self.ii[b] > 0.0:
                    self.diag[D_KE] += 0.5 * self.w[b] * self.w[b] / self.ii[b]
            self.x[b] += a * v
        for i in range(n):
            self.ang[i] += a * self.w[i]

    @ti.func
    def needs_rebuild(self):
        """Some grain has moved more than skin/2 since the list was built (or a rebuild was asked)."""
        half_skin2 = (0.5 * self.skin) ** 2
        for i in range(self.n):
            dx = self.x[i] + (1.0 - self.prm[THETA]) * self.prm[DT] * self.v[i] - self.nl.x_ref[i]
            if dx.dot(dx) > half_skin2:
                self.ist[REBUILD] = 1
        return self.ist[REBUILD]

    @ti.func
    def step(self, diag: ti.i32, window: ti.i32):
        self.predict()
        self.detect()
        if self.ist[ERROR] == 0:
            self.solve()
            if window:
                self.ist[AVG_COUNT] += 1
            self.finish(diag, window)
            self.ist[STEP] += 1

    @ti.kernel
    def _advance_serial(self, nsteps: ti.i32, diag_last: ti.i32, window: ti.i32) -> ti.i32:
        """Up to ``nsteps`` steps, the last ``window`` of them averaged; stops early (returning
        the steps done) when the neighbour list must be rebuilt first: the rebuild is its own
        kernel (it compiles faster apart)."""
        done = 0
        ti.loop_config(serialize=True)
        for s in range(nsteps):
            if self.ist[ERROR] == 0 and done == s:
                if self.needs_rebuild() == 0:
                    d = 0
                    if diag_last != 0 and s == nsteps - 1:
                        d = 1
                    if nsteps - s == window:
                        self.zero_window()
                    self.step(d, nsteps - s <= window)
                    done += 1
        return done

    @ti.kernel
    def _zero_diag(self):
        for k in range(16):
            self.diag[k] = 0.0

    def _check(self) -> None:
        e = int(self.ist[ERROR])
        if e == ERR_OVERFLOW:
            raise RuntimeError(f"neighbour list overflow: more than {self.nl.cap} pairs")
        if e == ERR_CONTACTS:
            raise RuntimeError(f"more than {self.cap} contacts in one step")

    def advance(self, nsteps: int, diagnostics: bool = True) -> dict:
        """Run ``nsteps`` steps; contact statistics from the last one, solver sums over all."""
        if self._tree is None or self._released:
            raise RuntimeError("this contact-dynamics system was released")
        self._zero_diag()
        left = nsteps
        window = min(self.average_steps, nsteps)
        self.ist[AVG_COUNT] = 0
        while left > 0:
            left -= int(self._advance_serial(left, int(diagnostics), window))
            self._check()
            if left > 0:
                self._rebuild()
        return self.diagnostics(diagnostics and nsteps > 0)

    def _rebuild(self) -> None:
        self._rebuild_serial()
        self.ist[REBUILD] = 0
        if self.nl.state[OVERFLOW]:
            self.ist[ERROR] = ERR_OVERFLOW
        self._check()

    def diagnostics(self, valid: bool = True) -> dict:
        d = self.diag.to_numpy()
        nc = d[D_NCONTACT]
        mean_f = d[D_SUMFN] / nc if nc > 0 else 0.0
        ratio = (d[D_UNBAL] / self.n) / mean_f if mean_f > 0 else float("inf")
        steps = max(d[D_STEPS], 1.0)
        return {
            "unbalanced_ratio": float(ratio) if valid else float("nan"),
            "kinetic_energy": float(d[D_KE]) if valid else float("nan"),
            "n_contacts": int(nc),
            "n_sliding": int(d[D_SLIDING]),
            "rebuilds": int(self.nl.state[REBUILDS]),
            "iterations": int(self.ist[ITER]),
            "residual": float(d[D_RES]),
            "mean_iterations": float(d[D_ITSUM] / steps),
            "unconverged_steps": int(d[D_UNCONV]),
            "candidates": int(self.ist[NC]),
        }

    # ------------------------------------------------------------------ state in and out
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
        self.ist[REBUILD] = 1

    def set_fixed(self, mask) -> None:
        """Grains in ``mask`` become fixed (infinite mass and inertia; prescribed velocity)."""
        mask = np.asarray(mask, bool)
        self._im[: self.n][mask] = 0.0
        self._ii[: self.n][mask] = 0.0
        self.im.from_numpy(self._im)
        self.ii.from_numpy(self._ii)

    def set_external_force(self, force) -> None:
        f = np.zeros((self.nb, 2))
        f[: self.n] = force
        self.f_ext.from_numpy(f)

    def state(self) -> dict:
        n = self.n
        return {
            "position": self.x.to_numpy()[:n],
            "velocity": self.v.to_numpy()[:n],
            "spin": self.w.to_numpy()[:n],
            "rotation": self.ang.to_numpy(),
        }

    def wall_positions(self) -> np.ndarray:
        xw = self.x.to_numpy()[self.n:]
        return np.array([xw[LEFT, 0], xw[RIGHT, 0], xw[BOTTOM, 1], xw[TOP, 1]])

    def wall_state(self) -> dict:
        """Wall positions, inward speeds, and the normal force of the grains on each wall: the
        mean over the last advance's averaging window (``average_steps``)."""
        vw = self.v.to_numpy()[self.n:]
        nrm = np.array(NORMALS)
        count = int(self.ist[AVG_COUNT])
        force = self.force_sum.to_numpy() / count if count else self.force.to_numpy()
        return {"pos": self.wall_positions(), "speed": (vw * nrm).sum(axis=1),
                "force": force, "n_contacts": self.n_wall_contacts.to_numpy()}

    @ti.kernel
    def _extract(self, a: ti.types.ndarray(), b: ti.types.ndarray(), src: ti.types.ndarray(),
                 point: ti.types.ndarray(), normal: ti.types.ndarray(), rn: ti.types.ndarray(),
                 rt: ti.types.ndarray(), flags: ti.types.ndarray(), gap: ti.types.ndarray(),
                 mean_rn: ti.types.ndarray(), mean_rt: ti.types.ndarray(),
                 pair_rn: ti.types.ndarray(), pair_rt: ti.types.ndarray()):
        count = self.ist[AVG_COUNT]
        for c in range(ti.cast(self.ist[NC], ti.i32)):
            a[c], b[c], src[c] = self.c_a[c], self.c_b[c], self.c_src[c]
            for q in ti.static(range(2)):
                point[c, q] = self.c_p[c][q]
                normal[c, q] = self.c_n[c][q]
            rn[c], rt[c], gap[c] = self.c_rn[c], self.c_rt[c], self.c_g[c]
            flags[c] = self.c_flag[c]
            mean_rn[c], mean_rt[c] = rn[c], rt[c]
            pair_rn[c], pair_rt[c] = rn[c], rt[c]
            if count > 0:
                s = self.c_src[c]
                h = ti.Vector.zero(float, 8)
                sl = 0
                if s >= 0:
                    h = self.nl.hist[s // 2]
                    sl = 2 * (s % 2)
                else:
                    q = -1 - s
                    h = self.whist[q // (4 * WALL_SLOTS), (q // WALL_SLOTS) % 4]
                    sl = 2 * (q % WALL_SLOTS)
                mean_rn[c], mean_rt[c] = h[4 + sl] / count, h[5 + sl] / count
                # both point slots of the pair (or grain and wall): what a pair seen with one point
                # at the last step carried over the window through either slot
                pair_rn[c], pair_rt[c] = (h[4] + h[6]) / count, (h[5] + h[7]) / count

    def step_contacts(self, all_candidates: bool = False) -> dict:
        """The contacts of the last step (those whose impulse averaged over the window is
        r_n > 0, or bonded, unless ``all_candidates``): bodies a, b (b ≥ N: wall b − N), source
        slot, point, normal (b → a), the last step's impulses r_n, r_t and their means over the
        averaging window (a pair seen with one point at the last step: both its slots' means,
        so that no pair's force is lost when its point count changed in the window), flags, gap
        (at the middle configuration of the last step)."""
        m = int(self.ist[NC])
        out = {"a": np.zeros(m, np.int32), "b": np.zeros(m, np.int32), "src": np.zeros(m, np.int32),
               "point": np.zeros((m, 2)), "normal": np.zeros((m, 2)), "rn": np.zeros(m),
               "rt": np.zeros(m), "flags": np.zeros(m, np.int32), "gap": np.zeros(m),
               "mean_rn": np.zeros(m), "mean_rt": np.zeros(m), "pair_rn": np.zeros(m), "pair_rt": np.zeros(m)}
        if m:
            self._extract(*out.values())
            # a pair (or grain and wall) with one point at the last step carries the window's
            # impulses of both its slots (the point count and slots change when polygons roll)
            key = out["a"].astype(np.int64) * self.nb + out["b"]
            _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
            one = cnt[inv] == 1
            out["mean_rn"][one], out["mean_rt"][one] = out["pair_rn"][one], out["pair_rt"][one]
        if not all_candidates:
            keep = (out["mean_rn"] > 0) | ((out["flags"] & BONDED) != 0)
            out = {k: v[keep] for k, v in out.items()}
        return out

    def contacts(self) -> dict:
        """Grain–grain contacts carrying force: pair (i<j), point, normal (j→i), f_n, f_t (along
        ẑ×n) the mean impulse over the averaging window over h, slipping (at the Coulomb limit and
        slipping at the last step), bonded; canonical order (i, j, point slot)."""
        c = self.step_contacts()
        g = c["b"] < self.n
        c = {k: v[g] for k, v in c.items()}
        order = np.lexsort((c["src"], c["b"], c["a"]))
        c = {k: v[order] for k, v in c.items()}
        h = self.dt
        return {"pair": np.column_stack([c["a"], c["b"]]).astype(np.int32), "point": c["point"],
                "normal": c["normal"], "fn": c["mean_rn"] / h, "ft": c["mean_rt"] / h,
                "slipping": (c["flags"] & SLIDING) != 0, "bonded": (c["flags"] & BONDED) != 0}

    def wall_contacts(self) -> dict:
        """Grain–wall contacts carrying force: grain, wall, point, normal (into the sample), f_n,
        f_t (means over the averaging window)."""
        c = self.step_contacts()
        w = c["b"] >= self.n
        c = {k: v[w] for k, v in c.items()}
        order = np.lexsort((-c["src"], c["a"]))
        c = {k: v[order] for k, v in c.items()}
        return {"grain": c["a"].astype(np.int32), "wall": (c["b"] - self.n).astype(np.int8),
                "point": c["point"], "normal": c["normal"], "fn": c["mean_rn"] / self.dt,
                "ft": c["mean_rt"] / self.dt}

    @ti.kernel
    def _bond_contacts(self) -> ti.i32:
        cnt = 0
        for i in range(self.n):
            for k in range(self.nl.start[i], self.nl.start[i + 1]):
                if self.nl.flags[k] & ACTIVE:
                    self.nl.flags[k] |= BONDED
                    cnt += 1
        return cnt

    @ti.kernel
    def _rebuild_serial(self):
        """Build the list at the next step's middle configuration, where detection happens (so
        a grain fast enough to move skin/2 in half a step cannot ask for a rebuild forever)."""
        a = (1.0 - self.prm[THETA]) * self.prm[DT]
        ti.loop_config(serialize=True)
        for _ in range(1):
            for i in range(self.n):
                self.x_next[i] = self.x[i] + a * self.v[i]
            self.nl.rebuild(self.x_next, self.radius0)

    @ti.kernel
    def _set_history(self, pair: ti.types.ndarray(), rn: ti.types.ndarray(), rt: ti.types.ndarray(),
                     bonded: ti.types.ndarray(), m: ti.i32) -> ti.i32:
        missing = 0
        ti.loop_config(serialize=True)
        for q in range(m):
            i, j = pair[q, 0], pair[q, 1]
            if i > j:
                i, j = j, i
            k = self.nl.find(i, j)
            if k < 0:
                missing += 1
            else:
                if self.nl.flags[k] & ACTIVE:  # the pair's second point
                    self.nl.hist[k][2] = rn[q]
                    self.nl.hist[k][3] = rt[q]
                else:
                    self.nl.hist[k][0] = rn[q]
                    self.nl.hist[k][1] = rt[q]
                self.nl.flags[k] |= ACTIVE
                if bonded[q] != 0:
                    self.nl.flags[k] |= BONDED
        return missing

    def set_history(self, pair, fn, ft, bonded) -> None:
        """Restore the contacts of a stored frame: which pairs touch (and are bonded), and
        their impulses f·h as the warm start of the next step."""
        self._rebuild()
        pair = np.ascontiguousarray(pair, dtype=np.int32).reshape(-1, 2)
        m = len(pair)
        if m:
            h = self.dt
            missing = self._set_history(pair, np.ascontiguousarray(fn, dtype=np.float64) * h,
                                        np.ascontiguousarray(ft, dtype=np.float64) * h,
                                        np.ascontiguousarray(bonded, dtype=np.int32), m)
            if missing:
                raise RuntimeError(f"{missing} stored contacts are not neighbours in this configuration")

    @ti.kernel
    def _zero_spin(self):
        for i in range(self.n):
            self.w[i] = 0.0

    @ti.kernel
    def _vertices_now(self):
        ti.loop_config(serialize=True)
        for _ in range(1):
            self.place_vertices()

    @ti.kernel
    def _probe(self, i: ti.i32, j: ti.i32, out: ti.types.ndarray()):
        ti.loop_config(serialize=True)
        for _ in range(1):
            cnt, nrm, p0, p1, g0, g1 = self.narrow_phase(i, j)
            out[0], out[1], out[2], out[3], out[4] = cnt, nrm[0], nrm[1], g0, g1
            out[5], out[6], out[7], out[8] = p0[0], p0[1], p1[0], p1[1]

    def pair_geometry(self, i: int, j: int) -> dict:
        """The narrow phase of grains i, j at the current positions (what a step would see)."""
        self._vertices_now()
        out = np.zeros(9)
        self._probe(i, j, out)
        cnt = int(out[0])
        return {"points": cnt, "normal": out[1:3], "gap": out[3:3 + max(cnt, 1)][:cnt],
                "point": np.array([out[5:7], out[7:9]])[:cnt]}

    def force_rebuild(self) -> None:
        """Rebuild the list at the start of the next step (frame boundaries)."""
        self.ist[REBUILD] = 1

    def n_pairs(self) -> int:
        return int(self.nl.state[N_PAIRS])
