"""Contact dynamics' contacts out and in: what a frame stores, and a stored frame restored.

Out: the contacts of the last step, their impulses over the averaging window as forces
(f = r̄/h), grain pairs and grain–wall contacts in canonical order. In: which pairs of a stored
frame touch (and are bonded), their impulses as the next step's warm start.
"""

import numpy as np
import taichi as ti

from gkin.core.frame import Contacts, WallContacts
from gkin.engines.cd.parameters import IST, WALL_SLOTS, decode_slot
from gkin.engines.shared.broadphase import ACTIVE, BONDED, N_PAIRS, SLIDING
from gkin.engines.shared.engine import EngineError


class ContactRecord:
    """Mixin of :class:`gkin.engines.cd.ContactDynamics`: contacts to and from the store."""

    def _place_impulse_history(self, fb) -> None:
        """The grain–wall impulses kept between steps (the pairs' are in the neighbour list)."""
        n = self.n
        # wall impulses per point slot: (r_n, r_t) × 2 for the warm start, then their sums over the
        # averaging window
        self.whist = ti.Vector.field(4 * WALL_SLOTS, float)
        fb.dense(ti.ij, (n, 4)).place(self.whist)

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
        self.ist[IST.AVG_COUNT] = 0

    @ti.kernel
    def _extract(
        self,
        a: ti.types.ndarray(),
        b: ti.types.ndarray(),
        src: ti.types.ndarray(),
        point: ti.types.ndarray(),
        normal: ti.types.ndarray(),
        rn: ti.types.ndarray(),
        rt: ti.types.ndarray(),
        flags: ti.types.ndarray(),
        gap: ti.types.ndarray(),
        mean_rn: ti.types.ndarray(),
        mean_rt: ti.types.ndarray(),
        pair_rn: ti.types.ndarray(),
        pair_rt: ti.types.ndarray(),
    ):
        count = self.ist[IST.AVG_COUNT]
        for c in range(ti.cast(self.ist[IST.NC], ti.i32)):
            a[c], b[c], src[c] = self.c_a[c], self.c_b[c], self.c_src[c]
            for q in ti.static(range(2)):
                point[c, q] = self.c_p[c][q]
                normal[c, q] = self.c_n[c][q]
            rn[c], rt[c], gap[c] = self.c_rn[c], self.c_rt[c], self.c_g[c]
            flags[c] = self.c_flag[c]
            mean_rn[c], mean_rt[c] = rn[c], rt[c]
            pair_rn[c], pair_rt[c] = rn[c], rt[c]
            if count > 0:
                wall, owner, slot = decode_slot(self.c_src[c])
                h = ti.Vector.zero(float, 8)
                if wall < 0:
                    h = self.nl.hist[owner]
                else:
                    h = self.whist[owner, wall]
                sl = 2 * slot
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
        m = int(self.ist[IST.NC])
        out = {
            "a": np.zeros(m, np.int32),
            "b": np.zeros(m, np.int32),
            "src": np.zeros(m, np.int32),
            "point": np.zeros((m, 2)),
            "normal": np.zeros((m, 2)),
            "rn": np.zeros(m),
            "rt": np.zeros(m),
            "flags": np.zeros(m, np.int32),
            "gap": np.zeros(m),
            "mean_rn": np.zeros(m),
            "mean_rt": np.zeros(m),
            "pair_rn": np.zeros(m),
            "pair_rt": np.zeros(m),
        }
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

    def contacts(self) -> Contacts:
        """Grain–grain contacts carrying force: pair (i<j), point, normal (j→i), f_n, f_t (along
        ẑ×n) the mean impulse over the averaging window over h, slipping (at the Coulomb limit and
        slipping at the last step), bonded; canonical order (i, j, point slot)."""
        c = self.step_contacts()
        g = c["b"] < self.n
        c = {k: v[g] for k, v in c.items()}
        order = np.lexsort((c["src"], c["b"], c["a"]))
        c = {k: v[order] for k, v in c.items()}
        h = self.dt
        return self._contacts(
            np.column_stack([c["a"], c["b"]]).astype(np.int32),
            c["point"],
            c["normal"],
            c["mean_rn"] / h,
            c["mean_rt"] / h,
            (c["flags"] & SLIDING) != 0,
            (c["flags"] & BONDED) != 0,
        )

    def wall_contacts(self) -> WallContacts:
        """Grain–wall contacts carrying force: grain, wall, point, normal (into the sample), f_n,
        f_t (means over the averaging window)."""
        c = self.step_contacts()
        w = c["b"] >= self.n
        c = {k: v[w] for k, v in c.items()}
        order = np.lexsort((-c["src"], c["a"]))
        c = {k: v[order] for k, v in c.items()}
        return WallContacts(
            grain=c["a"].astype(np.int32),
            wall=(c["b"] - self.n).astype(np.int8),
            point=c["point"],
            normal=c["normal"],
            fn=c["mean_rn"] / self.dt,
            ft=c["mean_rt"] / self.dt,
        )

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
    def _set_history(
        self,
        pair: ti.types.ndarray(),
        rn: ti.types.ndarray(),
        rt: ti.types.ndarray(),
        bonded: ti.types.ndarray(),
        m: ti.i32,
    ) -> ti.i32:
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
            missing = self._set_history(
                pair,
                np.ascontiguousarray(fn, dtype=np.float64) * h,
                np.ascontiguousarray(ft, dtype=np.float64) * h,
                np.ascontiguousarray(bonded, dtype=np.int32),
                m,
            )
            if missing:
                raise EngineError(f"{missing} stored contacts are not neighbours in this configuration")

    def restore_contacts(self, contacts: Contacts, wall_contacts: WallContacts, bonded) -> None:
        """A stored frame's contacts: the pairs that touch, bonds, impulses f·h (warm start)."""
        c = contacts
        self.set_history(c.pair, c.fn, c.ft, bonded)

    def restore_walls(self, inward_speed, force) -> None:
        """The walls' stored inward speeds (pressure-controlled walls carry their velocity); the
        forces are the next step's."""
        self.set_wall_speeds(inward_speed)
