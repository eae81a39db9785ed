"""The DEM's walls: positions, speeds and forces, the servo and the grain–wall springs
(their geometry and modes: :mod:`gkin.engines.shared.walls`).

Grain–wall contact: linear springs (kn_w, ks_w: contact stiffnesses, see
:mod:`gkin.core.timestep`), Coulomb friction μ_w (0 in the paper), the shear spring kept per
grain and wall.

Servo (PFC2D): the inward speed is u = G (σ_target − σ_wall), G = α A / (k_w N_c Δt), with A
the wall's current length × thickness and N_c its number of contacts; |u| ≤ u_max. α < 1 keeps
the wall's stiffness response below one step's worth of overlap change. With no contact the
wall approaches at u_max.

Isotropic (the preparation): the four walls close at one strain rate ε̇, each at the inward
speed ½ ε̇ L where L is the box length it shortens (W for the lateral walls, H for the others),
so the box keeps its shape. ε̇ is the PFC servo applied to the mean wall stress p:
ε̇ = α (σ_target − p) / (Δt S), with S = ⟨k_w N_c L / (2 L_wall t)⟩ over the walls the stress
response of the walls' contacts to a unit strain, |ε̇| ≤ ε̇_max and ½ |ε̇| max(W, H) ≤ u_max;
with no wall contact ε̇ = ε̇_max. ``outward only`` keeps ε̇ ≤ 0 (walls that only give way, while
grains grow in a fixed box).
"""

import taichi as ti

from gkin.engines.shared.slots import Slots
from gkin.engines.shared.walls import (
    AXIS,
    BOTTOM,
    ISOTROPIC,
    LEFT,
    RIGHT,
    SERVO,
    SIGN,
    TOP,
    VELOCITY,
    shortened,
    span,
    wall_normal,
)

# kn_w, ks_w, mu_w, servo gain α, u_max, thickness, isotropic ε̇_max, outward only (0/1)
PRM = Slots("KN", "KS", "MU", "ALPHA", "UMAX", "THICK", "ERATE", "OUTWARD")


@ti.data_oriented
class Walls:
    """The DEM's walls: positions, speeds and forces, the servo and the grain–wall springs.
    (Contact dynamics makes the walls bodies of its own: :mod:`gkin.engines.cd.bodies`.)"""

    def __init__(self, n: int, fb: ti.FieldsBuilder, parts: int = 1, exclusive_parts: bool = False):
        """``parts``: how many slabs of grains sum their wall forces apart (one per thread of the
        DEM's slab kernel); the parts are added in slab order, so the sums do not depend on how
        the threads interleave. ``exclusive_parts``: each part is summed by one thread only, so
        its sums are plain stores (otherwise, in a parallel loop, atomic adds)."""
        self.n = n
        self.parts = int(parts)
        self.exclusive_parts = bool(exclusive_parts)
        self.pos = ti.field(float)
        self.speed = ti.field(float)  # inward speed, m/s
        self.force = ti.field(float)  # normal force the grains exert on the wall, N (≥ 0)
        self.target = ti.field(float)  # servo target stress, Pa (compressive positive)
        self.set_speed = ti.field(float)  # prescribed inward speed (VELOCITY mode)
        self.mode = ti.field(ti.i32)
        self.n_contacts = ti.field(ti.i32)
        fb.dense(ti.i, 4).place(
            self.pos, self.speed, self.force, self.target, self.set_speed, self.mode, self.n_contacts
        )
        self.fs = ti.field(float)  # shear spring per grain and wall
        fb.dense(ti.ij, (n, 4)).place(self.fs)
        self.force_part = ti.field(float)
        self.nc_part = ti.field(ti.i32)
        # a row of 128 B (resp. 64 B) a part, of which the four walls use the first entries: two
        # threads' parts never share a cache line
        fb.dense(ti.ij, (self.parts, 16)).place(self.force_part)
        fb.dense(ti.ij, (self.parts, 16)).place(self.nc_part)
        self.prm = PRM.field(float, fb)

    @ti.func
    def begin_step(self):
        for p in ti.static(range(self.parts)):  # unrolled: a serial task, not a parallel loop
            for k in ti.static(range(4)):
                self.force_part[p, k] = 0.0
                self.nc_part[p, k] = 0

    @ti.func
    def sum_parts(self):
        """The walls' forces and contact counts of this step: the parts added in order."""
        for k in ti.static(range(4)):
            f = 0.0
            nc = 0
            for p in ti.static(range(self.parts)):
                f += self.force_part[p, k]
                nc += self.nc_part[p, k]
            self.force[k] = f
            self.n_contacts[k] = nc

    @ti.func
    def gap(self, k: ti.template(), p):
        """Distance from the wall to point p, along the inward normal."""
        g = 0.0
        if ti.static(SIGN[k] > 0):
            g = p[AXIS[k]] - self.pos[k]
        else:
            g = self.pos[k] - p[AXIS[k]]
        return g

    @ti.func
    def contact(self, i, p, v, w, radius, inv_mass, beta_n, beta_s, dt, part):
        """Force and moment of the four walls on grain i; accumulates the walls' reactions in
        ``part`` (the grain's slab).
        Returns (force, moment, number of contacts, sum of normal forces)."""
        f = ti.Vector([0.0, 0.0])
        mom = 0.0
        nc = 0
        sfn = 0.0
        kn, ks, mu = self.prm[PRM.KN], self.prm[PRM.KS], self.prm[PRM.MU]
        for k in ti.static(range(4)):
            pen = radius - self.gap(k, p)
            if pen > 0.0:
                mass = 0.0  # (a division only where a damped contact needs it, not every grain-step)
                if (beta_n > 0.0 or beta_s > 0.0) and inv_mass > 0.0:
                    mass = 1.0 / inv_mass
                nrm = wall_normal(k)
                t = ti.Vector([-nrm[1], nrm[0]])
                vw = self.speed[k] * nrm
                dv = v - vw
                fn = kn * pen
                if beta_n > 0.0:
                    fn -= 2.0 * beta_n * ti.sqrt(mass * kn) * dv.dot(nrm)
                fn_el = ti.max(fn, 0.0)
                fs = 0.0
                if mu > 0.0:
                    us = dv.dot(t) - radius * w
                    fs = self.fs[i, k] - ks * us * dt
                    if ti.abs(fs) > mu * fn_el:
                        fs = ti.math.sign(fs) * mu * fn_el
                    self.fs[i, k] = fs
                    if beta_s > 0.0:
                        fs -= 2.0 * beta_s * ti.sqrt(mass * ks) * us
                fw = fn * nrm + fs * t
                f += fw
                mom += -radius * fs
                if ti.static(self.exclusive_parts):
                    self.force_part[part, k] = self.force_part[part, k] + fn
                    self.nc_part[part, k] = self.nc_part[part, k] + 1
                else:  # atomic in a parallel loop
                    self.force_part[part, k] += fn
                    self.nc_part[part, k] += 1
                nc += 1
                sfn += ti.abs(fn)
            elif mu > 0.0:
                self.fs[i, k] = 0.0
        return f, mom, nc, sfn

    @ti.func
    def length(self, k: ti.template()):
        return span(k, self.pos[LEFT], self.pos[RIGHT], self.pos[BOTTOM], self.pos[TOP])

    @ti.func
    def stress(self, k: ti.template()):
        """Normal stress on wall k, Pa, compressive positive."""
        return self.force[k] / (self.length(k) * self.prm[PRM.THICK])

    @ti.func
    def shortened(self, k: ti.template()):
        """The box length wall k shortens when it moves in: W for the lateral walls, H otherwise."""
        return shortened(k, self.pos[LEFT], self.pos[RIGHT], self.pos[BOTTOM], self.pos[TOP])

    @ti.func
    def isotropic_rate(self, dt):
        """The strain rate ε̇ of the isotropic mode (module docstring), compaction positive."""
        p = 0.0
        stiff = 0.0
        nc = 0
        for k in ti.static(range(4)):
            p += 0.25 * self.stress(k)
            stiff += (
                0.25
                * self.prm[PRM.KN]
                * self.n_contacts[k]
                * self.shortened(k)
                / (2.0 * self.length(k) * self.prm[PRM.THICK])
            )
            nc += self.n_contacts[k]
        emax = self.prm[PRM.ERATE]
        e = emax
        if nc > 0 and stiff > 0.0:
            e = ti.min(ti.max(self.prm[PRM.ALPHA] * (self.target[0] - p) / (dt * stiff), -emax), emax)
        cap = 2.0 * self.prm[PRM.UMAX] / ti.max(self.shortened(LEFT), self.shortened(BOTTOM))
        e = ti.min(ti.max(e, -cap), cap)
        if self.prm[PRM.OUTWARD] != 0.0:
            e = ti.min(e, 0.0)
        return e

    @ti.func
    def update(self, dt):
        """Servo / drive the walls for one step, then move them."""
        self.sum_parts()
        e = 0.0
        if self.mode[0] == ISOTROPIC:
            e = self.isotropic_rate(dt)
        for k in ti.static(range(4)):
            u = 0.0
            if self.mode[k] == VELOCITY:
                u = self.set_speed[k]
            elif self.mode[k] == SERVO:
                umax = self.prm[PRM.UMAX]
                nc = self.n_contacts[k]
                if nc > 0:
                    area = self.length(k) * self.prm[PRM.THICK]
                    g = self.prm[PRM.ALPHA] * area / (self.prm[PRM.KN] * nc * dt)
                    u = g * (self.target[k] - self.stress(k))
                else:
                    u = umax
                u = ti.min(ti.max(u, -umax), umax)
            elif self.mode[k] == ISOTROPIC:
                u = 0.5 * e * self.shortened(k)
            self.speed[k] = u
        for k in ti.static(range(4)):  # move after every speed is known (the isotropic ones share W, H)
            self.pos[k] += SIGN[k] * self.speed[k] * dt
