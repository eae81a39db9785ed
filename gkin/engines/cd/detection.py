"""Contact dynamics' detection: the step's contacts at the middle configuration.

Every neighbour-list pair whose circumscribed circles come within the alert distance goes
through the narrow phase (:mod:`gkin.engines.cd.narrowphase`: disk–disk, polygon–disk,
polygon–polygon with up to two points), every grain near a wall through the wall geometry; a
point whose gap is below the alert distance becomes a contact, warm-started with the impulses
its slot (:mod:`gkin.engines.cd.parameters`) kept from the previous step, its Delassus block
W_αα and its Signorini bound u_min computed once (:mod:`gkin.engines.cd`, step 3 and 4).
"""

import numpy as np
import taichi as ti

from gkin.engines.cd.narrowphase import cross2, disk_disk, polygon_disk, polygon_polygon
from gkin.engines.cd.parameters import (
    ATOMIC,
    ERR_CONTACTS,
    ERR_OVERFLOW,
    IST,
    PER_THREAD,
    PRM,
    SERIAL,
    WALL_SLOTS,
    encode_slot,
    encode_wall_slot,
)
from gkin.engines.shared.broadphase import BONDED
from gkin.engines.shared.walls import wall_normal


class Detection:
    """Mixin of :class:`gkin.engines.cd.ContactDynamics`: broad-phase upkeep and narrow phase."""

    def _place_contacts(self, fb) -> None:
        """The step's contact list, which detection fills and the solver reads: ``cap`` entries
        (in the threads kernel a region of it for each thread's detection)."""
        n = self.n
        # contacts of the current step
        self.cap = 6 * n + 8 * 4 + 64
        if self.kernel == "threads":  # a region of the list for each thread's detection (parallel.py)
            self.region_cap = 8 * (-(-n // self.parts)) + 64
            self.cap = self.parts * self.region_cap
        cap = self.cap
        # what the local solver reads and writes, interleaved per contact
        self.c_a = ti.field(ti.i32)
        self.c_b = ti.field(ti.i32)
        self.c_n = ti.Vector.field(2, float)
        self.c_ca = ti.Vector.field(2, float)  # (r_a × n, r_a × t): body a's lever arms on n and t
        self.c_cb = ti.Vector.field(2, float)
        self.c_umin = ti.field(float)
        self.c_mu = ti.field(float)
        self.c_wnn = ti.field(float)
        self.c_wnt = ti.field(float)
        self.c_wtt = ti.field(float)
        self.c_idet = ti.field(float)  # 1 / (W_nn W_tt − W_nt²)
        self.c_rn = ti.field(float)
        self.c_rt = ti.field(float)
        self.c_flag = ti.field(ti.i32)
        fb.dense(ti.i, cap).place(
            self.c_a,
            self.c_b,
            self.c_n,
            self.c_ca,
            self.c_cb,
            self.c_umin,
            self.c_mu,
            self.c_wnn,
            self.c_wnt,
            self.c_wtt,
            self.c_idet,
            self.c_rn,
            self.c_rt,
            self.c_flag,
        )
        self.c_src = ti.field(ti.i32)
        self.c_p = ti.Vector.field(2, float)
        self.c_g = ti.field(float)
        fb.dense(ti.i, cap).place(self.c_src, self.c_p, self.c_g)

    @ti.func
    def add_contact(self, a, b, nrm, p, g, src, rn, rt, mu, bonded, mode: ti.template(), part):
        """Append contact (a, b) to this step's list, warm-started with (rn, rt): at once on the
        bodies (``mode`` SERIAL); or the warm start left to the lanes (gkin.engines.cd.parallel),
        the contact put in thread ``part``'s region of the list (PER_THREAD: the threads kernel,
        which then moves the regions together) or at an atomically counted place (ATOMIC)."""
        if ti.static(mode == PER_THREAD):
            k = self.region_count[part]
            if k >= self.region_cap:
                self.ist[IST.ERROR] = ERR_CONTACTS
            else:
                self.region_count[part] = k + 1
                self.put_contact(part * self.region_cap + k, a, b, nrm, p, g, src, rn, rt, mu, bonded)
        elif ti.static(mode == ATOMIC):
            c = ti.cast(ti.atomic_add(self.ist[IST.NC], 1), ti.i32)
            if c >= self.cap:
                self.ist[IST.ERROR] = ERR_CONTACTS
            else:
                self.put_contact(c, a, b, nrm, p, g, src, rn, rt, mu, bonded)
        else:
            c = ti.cast(self.ist[IST.NC], ti.i32)
            if c >= self.cap:
                self.ist[IST.ERROR] = ERR_CONTACTS
            else:
                self.ist[IST.NC] = self.ist[IST.NC] + 1
                self.put_contact(c, a, b, nrm, p, g, src, rn, rt, mu, bonded)
                self.warm_start(c)

    @ti.func
    def put_contact(self, c, a, b, nrm, p, g, src, rn, rt, mu, bonded):
        """Contact c: its geometry, Delassus block W_αα, Signorini bound and warm-start impulses."""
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
        self.c_idet[c] = 1.0 / (self.c_wnn[c] * self.c_wtt[c] - self.c_wnt[c] * self.c_wnt[c])
        un0 = (self.v0[a] - self.v0[b]).dot(nrm) + self.w0[a] * an - self.w0[b] * bn
        umin = 0.0
        if not bonded:
            h = self.prm[PRM.DT]
            if g > 0.0:  # the gap at the next detection, g + h u_n⁺, may close but not go below 0
                umin = -g / h
            else:
                # restitution; a fraction β of the interpenetration removed; never deeper than MAX_PEN
                umin = ti.max(
                    self.prm[PRM.RESTITUTION] * ti.max(-un0, 0.0),
                    -self.prm[PRM.CORRECTION] * g / h,
                    -(g + self.prm[PRM.MAX_PEN]) / h,
                )
        self.c_a[c], self.c_b[c], self.c_src[c] = a, b, src
        self.c_flag[c] = bonded
        self.c_n[c], self.c_ca[c], self.c_cb[c], self.c_p[c] = nrm, ti.Vector([an, at]), ti.Vector([bn, bt]), p
        self.c_g[c], self.c_umin[c], self.c_mu[c] = g, umin, mu
        r_n, r_t = rn, rt
        if not bonded and rn < 0.0:
            r_n, r_t = 0.0, 0.0
        self.c_rn[c], self.c_rt[c] = r_n, r_t

    @ti.func
    def warm_start(self, c):
        """Contact c's warm-start impulses onto its two bodies."""
        a, b = self.c_a[c], self.c_b[c]
        nrm = self.c_n[c]
        tng = ti.Vector([-nrm[1], nrm[0]])
        p = self.c_p[c]
        ra = p - self.x[a]
        rb = p - self.x[b]
        imp = self.c_rn[c] * nrm + self.c_rt[c] * tng
        self.v[a] = self.v[a] + (self.im[a] * imp)
        self.w[a] = self.w[a] + (self.ii[a] * cross2(ra, imp))
        self.v[b] = self.v[b] - (self.im[b] * imp)
        self.w[b] = self.w[b] - (self.ii[b] * cross2(rb, imp))

    @ti.func
    def narrow_phase(self, i, j, cutoff):
        """Narrow phase of grains i, j: (number of points 0–2, normal j → i, points, gaps)
        (:mod:`gkin.engines.cd.narrowphase`); two polygons farther apart than ``cutoff`` may come
        back with no point."""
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
            m, p0, g0 = polygon_disk(self.wv, self.wn, pg, self.nv[pg], self.x[dk], self.radius[dk])
            nrm = sgn * m
        else:
            cnt, nrm, p0, p1, g0, g1 = polygon_polygon(self.wv, self.wn, i, nvi, j, nvj, ri + rj, cutoff, self.vmax)
        return cnt, nrm, p0, p1, g0, g1

    @ti.func
    def wall_geometry(self, i, kw):
        """Grain i against wall kw: (number of points, normal, points, gaps); a polygon's two
        vertices nearest the wall, in vertex order."""
        nrm = wall_normal(kw)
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
        self.ist[IST.NC] = 0
        self.detect_grains(0, self.n, SERIAL, 0)

    @ti.func
    def detect_grains(self, lo, hi, mode: ti.template(), part):
        """The contacts of grains lo … hi − 1: their pairs of the (half) neighbour list, then
        their walls (:meth:`add_contact`)."""
        n = self.n
        alert = self.prm[PRM.ALERT]
        mu = self.prm[PRM.MU]
        mu_w = self.prm[PRM.MU_W]
        nl = self.nl
        for i in range(lo, hi):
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
                    cnt, nrm, p0, p1, g0, g1 = self.narrow_phase(i, j, lim)
                    for s in range(cnt):
                        p, g, rn, rt = p0, g0, old[0], old[1]
                        if s == 1:
                            p, g, rn, rt = p1, g1, old[2], old[3]
                        if g <= lim:
                            self.add_contact(i, j, nrm, p, g, encode_slot(k, s), rn, rt, mu, bonded, mode, part)
        for q in range(4 * lo, 4 * hi):
            i = q // 4
            kw = q % 4
            old = self.whist[i, kw]
            for s4 in ti.static(range(2 * WALL_SLOTS)):
                self.whist[i, kw][s4] = 0.0
            gc = (self.x[i] - self.x[n + kw]).dot(wall_normal(kw)) - self.radius[i]
            if gc <= alert:
                cnt, nrm, p0, p1, g0, g1 = self.wall_geometry(i, kw)
                for s in range(cnt):
                    p, g, rn, rt = p0, g0, old[0], old[1]
                    if s == 1:
                        p, g, rn, rt = p1, g1, old[2], old[3]
                    if g <= alert:
                        self.add_contact(i, n + kw, nrm, p, g, encode_wall_slot(i, kw, s), rn, rt, mu_w, 0, mode, part)

    @ti.func
    def needs_rebuild(self):
        """Some grain has moved more than skin/2 since the list was built (or a rebuild was asked)."""
        half_skin2 = (0.5 * self.skin) ** 2
        for i in range(self.n):
            dx = self.x[i] + (1.0 - self.prm[PRM.THETA]) * self.prm[PRM.DT] * self.v[i] - self.nl.x_ref[i]
            if dx.dot(dx) > half_skin2:
                self.ist[IST.REBUILD] = 1
        return self.ist[IST.REBUILD]

    @ti.func
    def rebuild_at_middle(self):
        """Build the list at the next step's middle configuration, where detection happens (so
        a grain fast enough to move skin/2 in half a step cannot ask for a rebuild forever)."""
        a = (1.0 - self.prm[PRM.THETA]) * self.prm[PRM.DT]
        for i in range(self.n):
            self.x_next[i] = self.x[i] + a * self.v[i]
        self.nl.rebuild(self.x_next, self.radius0)

    @ti.kernel
    def _rebuild_serial(self):
        ti.loop_config(serialize=True)
        for _ in range(1):
            self.rebuild_at_middle()

    @ti.kernel
    def _rebuild_parallel(self):
        """In top-level (parallel) loops: the colours kernel's (the GPU's), with the list's
        parallel build (``NeighbourList(parallel=True)``), entry for entry the serial one."""
        self.rebuild_at_middle()

    def _rebuild(self) -> None:
        if self.nl.parallel:
            self._rebuild_parallel()
        else:
            self._rebuild_serial()
        self.ist[IST.REBUILD] = 0
        if self._list_overflowed():
            self.ist[IST.ERROR] = ERR_OVERFLOW
        self._check()

    @ti.kernel
    def _probe(self, i: ti.i32, j: ti.i32, out: ti.types.ndarray()):
        ti.loop_config(serialize=True)
        for _ in range(1):
            cnt, nrm, p0, p1, g0, g1 = self.narrow_phase(i, j, 1e300)
            out[0], out[1], out[2], out[3], out[4] = cnt, nrm[0], nrm[1], g0, g1
            out[5], out[6], out[7], out[8] = p0[0], p0[1], p1[0], p1[1]

    def pair_geometry(self, i: int, j: int) -> dict:
        """The narrow phase of grains i, j at the current positions (what a step would see)."""
        self._vertices_now()
        out = np.zeros(9)
        self._probe(i, j, out)
        cnt = int(out[0])
        return {
            "points": cnt,
            "normal": out[1:3],
            "gap": out[3 : 3 + max(cnt, 1)][:cnt],
            "point": np.array([out[5:7], out[7:9]])[:cnt],
        }
