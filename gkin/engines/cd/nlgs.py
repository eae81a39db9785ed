"""Contact dynamics' solver: non-linear Gauss–Seidel over the step's contacts.

Each local problem (Signorini–Coulomb on one contact, the others frozen) is solved exactly;
the body velocities take each impulse change at once, so W_αβ (α ≠ β) is never assembled.
Convergence: LMGC90's "Quad" norm, ‖Δr‖/‖r‖ over a sweep below the tolerance, checked every
``check_every`` sweeps; sweep order by name (``SWEEP_ORDERS``). :mod:`gkin.engines.cd`, step 4.

Active set: the first sweep of a step and every checked sweep visit every candidate (every pair
within the alert distance); the sweeps between visit only the contacts that carried an impulse
(or are bonded) after the last full sweep. A candidate left out keeps r = 0 for those sweeps; a
contact closing meanwhile is caught by the next full sweep, and convergence is only ever declared
on a full sweep, so the answer meets the same criterion over every candidate. Only the full
sweeps sum |Δr|² and |r|² (the sweeps between are never checked): the same answer, bit for bit,
at 1.09–1.12× the contact iterations a second of summing on every sweep (benchmarks/log/2026-12-15_to_18.md).
(On the Tab. II samples a third to a half of the candidates carry no force; over-relaxation of
the local solutions, ω = 1.2 and 1.4, was measured to need more sweeps, not fewer, and is not
offered.)
"""

import taichi as ti

from gkin.engines.cd.parameters import ALTERNATING, BACKWARD, DIAG, IST, PRM, SHUFFLED, SWEEP_ORDERS


class NLGS:
    """Mixin of :class:`gkin.engines.cd.ContactDynamics`: the local solver and the sweeps."""

    def _place_solver(self, fb) -> None:
        """The sweeps' own: the contacts visited between two full sweeps."""
        cap = self.cap
        self.c_active = ti.field(ti.i32)  # the sweeps between two full ones visit these (nlgs.py)
        fb.dense(ti.i, cap).place(self.c_active)

    def set_solver(
        self,
        *,
        dt: float,
        theta: float = 0.5,
        restitution: float = 0.0,
        alert: float,
        tolerance: float = 1e-4,
        max_iterations: int = 1000,
        check_every: int = 10,
        order: str = "forward",
        average_steps: int = 1,
    ) -> None:
        """``average_steps`` K: the wall forces and contact forces reported after an advance are the
        means over its last K steps (1: the last step's impulses over h)."""
        self.dt = dt
        self.average_steps = max(1, int(average_steps))
        self.prm[PRM.THETA], self.prm[PRM.RESTITUTION], self.prm[PRM.ALERT] = theta, restitution, alert
        self.prm[PRM.TOL] = tolerance
        self.prm[PRM.REACH] = 2.0 * self.r_hi + alert  # the farthest centres of a contact (parallel.py)
        self.ist[IST.MAXIT], self.ist[IST.CHECK] = int(max_iterations), int(check_every)
        if order not in SWEEP_ORDERS:
            raise ValueError(f"sweep order {order!r}: must be one of {', '.join(SWEEP_ORDERS)}")
        self.ist[IST.ORDER] = SWEEP_ORDERS.index(order)

    def set_tolerance(self, tolerance: float, max_iterations: int | None = None) -> None:
        self.prm[PRM.TOL] = tolerance
        if max_iterations is not None:
            self.ist[IST.MAXIT] = int(max_iterations)

    @ti.func
    def local_solve(self, c):
        """Solve contact c exactly with the others frozen; returns |Δr|², |r|²."""
        a, b = self.c_a[c], self.c_b[c]
        nrm = self.c_n[c]
        tng = ti.Vector([-nrm[1], nrm[0]])
        ca, cb = self.c_ca[c], self.c_cb[c]  # (r × n, r × t) of each body, fixed over the step
        dv = self.v[a] - self.v[b]
        wa, wb = self.w[a], self.w[b]
        un = dv.dot(nrm) + wa * ca[0] - wb * cb[0]
        ut = dv.dot(tng) + wa * ca[1] - wb * cb[1]
        wnn, wnt, wtt = self.c_wnn[c], self.c_wnt[c], self.c_wtt[c]
        idet = self.c_idet[c]
        rn0, rt0 = self.c_rn[c], self.c_rt[c]
        fn = un - (wnn * rn0 + wnt * rt0) - self.c_umin[c]  # free local velocity, shifted
        ft = ut - (wnt * rn0 + wtt * rt0)
        rn, rt = 0.0, 0.0
        if self.c_flag[c] != 0:  # bonded: bilateral
            rn = -(wtt * fn - wnt * ft) * idet
            rt = -(wnn * ft - wnt * fn) * idet
        elif fn < 0.0:
            mu = self.c_mu[c]
            sn = -(wtt * fn - wnt * ft) * idet  # sticking
            st = -(wnn * ft - wnt * fn) * idet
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
        # plain stores, not +=: in the parallel kernels Taichi would make a += on a field atomic,
        # and no two threads ever share these bodies (gkin.engines.cd.parallel)
        self.v[a] = self.v[a] + self.im[a] * imp
        self.w[a] = self.w[a] + self.ii[a] * (drn * ca[0] + drt * ca[1])  # r_a × (Δr_n n + Δr_t t)
        self.v[b] = self.v[b] - self.im[b] * imp
        self.w[b] = self.w[b] - self.ii[b] * (drn * cb[0] + drt * cb[1])
        self.c_rn[c], self.c_rt[c] = rn, rt
        return drn * drn + drt * drt, rn * rn + rt * rt

    @ti.func
    def slip(self, c):
        """Tangential relative velocity u_t at contact c, from the current velocities."""
        a, b = self.c_a[c], self.c_b[c]
        tng = ti.Vector([-self.c_n[c][1], self.c_n[c][0]])
        return (self.v[a] - self.v[b]).dot(tng) + self.w[a] * self.c_ca[c][1] - self.w[b] * self.c_cb[c][1]

    @ti.func
    def coprime_stride(self, m):
        """A stride coprime with m (a permutation of 0..m−1 by s ↦ s·stride mod m)."""
        stride = 1
        if m > 2:
            stride = ti.cast(0.618 * m, ti.i32) + 1
            while True:
                a, bb = stride, m
                while bb != 0:
                    a, bb = bb, a % bb
                if a == 1:
                    break
                stride += 1
        return stride

    @ti.func
    def sweep_position(self, s, na, stride, backward, shuffled):
        """Where in a list of na contacts the s-th local solve of a sweep is (the sweep order)."""
        q = s
        if backward:
            q = na - 1 - s
        elif shuffled:
            q = ti.cast((ti.cast(s, ti.i64) * stride) % na, ti.i32)
        return q

    @ti.func
    def solve(self):
        """Non-linear Gauss–Seidel to the tolerance (or max_iterations sweeps)."""
        m = ti.cast(self.ist[IST.NC], ti.i32)
        maxit = ti.cast(self.ist[IST.MAXIT], ti.i32)
        check = ti.cast(self.ist[IST.CHECK], ti.i32)
        order = self.ist[IST.ORDER]
        tol = self.prm[PRM.TOL]
        it = 0
        res = 0.0
        done = m == 0
        while not done:
            full = it == 0 or (it + 1) % check == 0 or it + 1 >= maxit
            na = m
            if not full:
                na = ti.cast(self.ist[IST.N_ACTIVE], ti.i32)
            stride = 1
            if order == SHUFFLED:
                stride = self.coprime_stride(na)
            sd, sr = 0.0, 0.0
            backward = order == BACKWARD or (order == ALTERNATING and it % 2 == 1)
            if full:  # the first sweep and the checked ones: every candidate, |Δr|² and |r|² summed
                for s in range(na):
                    d2, r2 = self.local_solve(self.sweep_position(s, na, stride, backward, order == SHUFFLED))
                    sd += d2
                    sr += r2
            elif not backward and order != SHUFFLED:  # the sweeps between: no sums (never checked);
                for s in range(na):  # forward written out: through sweep_position, 0.90x (polygons)
                    self.local_solve(self.c_active[s])
            else:
                for s in range(na):
                    self.local_solve(self.c_active[self.sweep_position(s, na, stride, backward, order == SHUFFLED)])
            it += 1
            if full:  # the contacts carrying an impulse, in sweep order
                k = 0
                for c in range(m):
                    if self.c_rn[c] != 0.0 or self.c_flag[c] != 0:
                        self.c_active[k] = c
                        k += 1
                self.ist[IST.N_ACTIVE] = k
            if it % check == 0 or it >= maxit:
                res = 0.0
                if sr > 0.0:
                    res = ti.sqrt(sd / sr)
                if res < tol or it >= maxit:
                    done = True
        self.record_solve(it, res)

    @ti.func
    def record_solve(self, it, res):
        """The step's sweeps and residual, and the sums over the advance's steps."""
        self.ist[IST.ITER] = it
        self.diag[DIAG.RES] = res
        self.diag[DIAG.ITSUM] = self.diag[DIAG.ITSUM] + it
        self.diag[DIAG.STEPS] = self.diag[DIAG.STEPS] + 1
        if it >= ti.cast(self.ist[IST.MAXIT], ti.i32) and res >= self.prm[PRM.TOL]:
            self.diag[DIAG.UNCONV] = self.diag[DIAG.UNCONV] + 1
