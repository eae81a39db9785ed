"""Local kinematic variables δl for pairs (n, m) over an increment (branch l = x_m − x_n).

- ``centres``: relative displacement of the centres, δl = δu_m − δu_n (any neighbour definition).
- ``contact_point``: eq. 1 for rigid grains, exact at finite rotation: the displacement of the
  contact point C of frame a as a point of m minus as a point of n,
  δc = δu_m − δu_n + (R(δθ_m) − I) r_m − (R(δθ_n) − I) r_n,  r_m = G_m C, r_n = G_n C,
  R(θ) the rotation by θ. Its first-order form is the paper's eq. 1,
  δu_m − δu_n + e₃ × (δθ_m r_m − δθ_n r_n), e₃ × (ω r) = ω (−r_y, r_x): kept as
  ``contact_point_linear`` for comparison only — grains turn tens of degrees between stored
  frames, where it is wrong by |r| δθ²/2.
- ``contact_point_rate``: the rate form of eq. 1 from the velocities and spins stored at frame
  a, times the increment's duration: δt [v_m − v_n + e₃ × (ω_m r_m − ω_n r_n)] (the
  instantaneous field, with no finite-increment error and all the frame's vibration).

Contact variables are per grain pair: a pair touching at two points (polygon sides in contact)
is one contact whose point C is the midpoint of its two points.
"""

from __future__ import annotations

import numpy as np

from gkin.analysis.items import LocalVariable
from gkin.analysis.neighbours import canonical_pairs
from gkin.analysis.plugins import hookimpl


def centres(inc, pairs) -> np.ndarray:
    pairs = np.asarray(pairs, dtype=np.int64)
    u = inc.displacement
    return u[pairs[:, 1]] - u[pairs[:, 0]]


def cross_e3(w, r):
    """e₃ × (w r) for scalars w (M,) and vectors r (M,2)."""
    return w[:, None] * np.column_stack([-r[:, 1], r[:, 0]])


def rotate_minus_identity(theta, r):
    """(R(θ) − I) r for angles θ (M,) and vectors r (M,2)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.column_stack([(c - 1.0) * r[:, 0] - s * r[:, 1], s * r[:, 0] + (c - 1.0) * r[:, 1]])


def pair_keys(pairs, n_grains: int) -> np.ndarray:
    """One integer per unordered pair: min·N + max."""
    p = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    return np.minimum(p[:, 0], p[:, 1]) * n_grains + np.maximum(p[:, 0], p[:, 1])


def contact_points(contacts: dict, n_grains: int) -> tuple[np.ndarray, np.ndarray]:
    """The contacts of a frame per grain pair: (sorted pair keys (P,), contact point (P,2)) —
    the mean of the pair's stored points (the midpoint for a pair touching at two points)."""
    pair = np.asarray(contacts.get("pair", np.zeros((0, 2))), dtype=np.int64).reshape(-1, 2)
    point = np.asarray(contacts.get("point", np.zeros((0, 2))), dtype=float).reshape(-1, 2)
    keys, inv = np.unique(pair_keys(pair, n_grains), return_inverse=True)
    cnt = np.bincount(inv, minlength=len(keys)).astype(float)
    mid = np.column_stack([np.bincount(inv, weights=point[:, i], minlength=len(keys)) for i in range(2)])
    return keys, mid / np.maximum(cnt, 1.0)[:, None]


def _points_of(inc, pairs, name: str):
    """The contact point of frame a of each pair (either orientation); refuses non-contacts."""
    keys, mid = contact_points(inc.contacts, inc.n)
    kp = pair_keys(pairs, inc.n)
    pos = np.clip(np.searchsorted(keys, kp), 0, max(len(keys) - 1, 0))
    found = keys[pos] == kp if len(keys) else np.zeros(len(kp), bool)
    if not np.all(found):
        raise ValueError(
            f"variable = {name!r}: defined for contact pairs only "
            f"({int(np.sum(~found))} of {len(pairs)} pairs are not contacts of frame {inc.a})"
        )
    return mid[pos]


def _contact_arms(inc, pairs, name):
    # default: every contact of frame a, one per grain pair
    pairs = canonical_pairs(inc.contact_pairs()) if pairs is None else np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    if len(pairs) == 0:
        return pairs, None, None
    c = _points_of(inc, pairs, name)
    n, m = pairs[:, 0], pairs[:, 1]
    return pairs, c - inc.position[m], c - inc.position[n]


def _eq1(inc, pairs, name, moved):
    """δu_m − δu_n + moved(δθ_m, r_m) − moved(δθ_n, r_n) for contact pairs of frame a."""
    pairs, r_m, r_n = _contact_arms(inc, pairs, name)
    if r_m is None:
        return np.zeros((0, 2))
    n, m = pairs[:, 0], pairs[:, 1]
    u, w = inc.displacement, inc.rotation
    return u[m] - u[n] + moved(w[m], r_m) - moved(w[n], r_n)


def contact_point(inc, pairs=None) -> np.ndarray:
    """Eq. 1, exact for rigid grains at finite rotation (default pairs: every contact of frame a)."""
    return _eq1(inc, pairs, "contact_point", rotate_minus_identity)


def contact_point_linear(inc, pairs=None) -> np.ndarray:
    """Eq. 1 as printed (first order in the rotation increments)."""
    return _eq1(inc, pairs, "contact_point_linear", cross_e3)


def contact_point_rate(inc, pairs=None) -> np.ndarray:
    """The rate form of eq. 1 at frame a, times the increment's duration."""
    if inc.velocity is None or inc.spin is None:
        raise ValueError("variable = 'contact_point_rate': the increment has no stored velocities and spins")
    pairs, r_m, r_n = _contact_arms(inc, pairs, "contact_point_rate")
    if r_m is None:
        return np.zeros((0, 2))
    n, m = pairs[:, 0], pairs[:, 1]
    v, w = inc.velocity, inc.spin
    return inc.duration * (v[m] - v[n] + cross_e3(w[m], r_m) - cross_e3(w[n], r_n))


@hookimpl
def gkin_local_variables():
    return [
        LocalVariable("centres", centres, doc="δu_m − δu_n"),
        LocalVariable(
            "contact_point",
            contact_point,
            contacts_only=True,
            version="2",
            rotations="contact_point",
            doc="eq. 1, exact rotations: δu_m − δu_n + (R(δθ_m) − I) r_m − (R(δθ_n) − I) r_n",
        ),
        LocalVariable(
            "contact_point_linear",
            contact_point_linear,
            contacts_only=True,
            rotations="contact_point_linear",
            doc="eq. 1 as printed: δu_m − δu_n + e₃ × (δθ_m r_m − δθ_n r_n) (first order)",
        ),
        LocalVariable(
            "contact_point_rate",
            contact_point_rate,
            contacts_only=True,
            rotations="contact_point_linear",
            doc="eq. 1 from the velocities and spins of frame a, × the increment's duration",
        ),
    ]
