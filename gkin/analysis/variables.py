"""Local kinematic variables δl for pairs (n, m) over an increment (branch l = x_m − x_n).

- ``centres``: relative displacement of the centres, δl = δu_m − δu_n (any neighbour definition).
- ``contact_point``: eq. 1, relative displacement of the contact point C as a point of m minus as
  a point of n:  δc = δu_m − δu_n + e₃ × (δω_m r_m − δω_n r_n),  r_m = G_m C, r_n = G_n C,
  with e₃ × (ω r) = ω (−r_y, r_x). Defined for contact pairs only (C is the stored contact point
  of frame a).
"""

from __future__ import annotations

import numpy as np

from gkin.analysis.items import LocalVariable
from gkin.analysis.plugins import hookimpl


def centres(inc, pairs) -> np.ndarray:
    pairs = np.asarray(pairs, dtype=np.int64)
    u = inc.displacement
    return u[pairs[:, 1]] - u[pairs[:, 0]]


def _cross_e3(w, r):
    """e₃ × (w r) for scalars w (M,) and vectors r (M,2)."""
    return w[:, None] * np.column_stack([-r[:, 1], r[:, 0]])


def contact_point(inc, pairs=None) -> np.ndarray:
    """Eq. 1 for contact pairs of frame a (default: all of them)."""
    cp = inc.contact_pairs()
    point = np.asarray(inc.contacts.get("point", np.zeros((0, 2))))
    if pairs is None:
        pairs = cp
    pairs = np.asarray(pairs, dtype=np.int64)
    if len(pairs) == 0:
        return np.zeros((0, 2))
    # look the pairs up among the contacts (either orientation)
    n_grains = inc.n
    key_c = np.minimum(cp[:, 0], cp[:, 1]) * n_grains + np.maximum(cp[:, 0], cp[:, 1])
    key_p = np.minimum(pairs[:, 0], pairs[:, 1]) * n_grains + np.maximum(pairs[:, 0], pairs[:, 1])
    order = np.argsort(key_c)
    pos = np.searchsorted(key_c[order], key_p)
    pos = np.clip(pos, 0, max(len(order) - 1, 0))
    found = len(order) > 0
    if not found or not np.all(key_c[order][pos] == key_p):
        missing = int(np.sum(~(key_c[order][pos] == key_p))) if found else len(pairs)
        raise ValueError(f"variable = 'contact_point': defined for contact pairs only "
                         f"({missing} of {len(pairs)} pairs are not contacts of frame {inc.a})")
    c = point[order][pos]
    n, m = pairs[:, 0], pairs[:, 1]
    x, u, w = inc.position, inc.displacement, inc.rotation
    r_m, r_n = c - x[m], c - x[n]
    return u[m] - u[n] + _cross_e3(w[m], r_m) - _cross_e3(w[n], r_n)


@hookimpl
def gkin_local_variables():
    return [
        LocalVariable("centres", centres, doc="δu_m − δu_n"),
        LocalVariable("contact_point", contact_point, contacts_only=True,
                      doc="eq. 1: δu_m − δu_n + e₃ × (δω_m r_m − δω_n r_n)"),
    ]
