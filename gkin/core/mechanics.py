"""Quantities the engines and the analyses compute the same way (numpy, the lowest layer).

- *Sliding* (:func:`at_coulomb_limit`), the one meaning of both engines, PFC2D's: a contact is
  at the Coulomb limit, |f_t| ≥ μ f_n (1 − ε) with f_n > 0 and ε = ``SLIDING_TOLERANCE`` = 1e-3
  (a tenth of a percent below the limit still counts: the DEM's capped spring is exactly at it
  only to round-off, contact dynamics' mean force over a window to the solver's tolerance); a
  bond never slides. Contact dynamics also stores its own flag ``slipping``: at the limit *and*
  slipping at the frame's last step (a rigid contact can sit at the limit without slipping).
- *Love–Weber stress* (:func:`love_weber_stress`): σ_ab = (1/V) Σ_p Σ_c (x_c − x_p)_a f_b over
  the grains p and their contacts c with grains and walls, V = W H t; tension positive.
- *Rest* (:func:`rest_measures`): the grains' mass-mean velocity |Σ m v| / Σ m (a uniform drift,
  which no unbalanced force sees) and their rms spin times radius sqrt(⟨(ω R)²⟩) (the rattlers'
  free spins): what a sample that starts a test at rest keeps small against the loading's wall
  speed (the preparation's check, the ``state`` analysis at every frame).
"""

from __future__ import annotations

import numpy as np

SLIDING_TOLERANCE = 1e-3


def at_coulomb_limit(fn, ft, mu: float, bonded=None, eps: float = SLIDING_TOLERANCE) -> np.ndarray:
    """Mask of the contacts at the Coulomb limit (the module docstring)."""
    fn, ft = np.asarray(fn, dtype=np.float64), np.asarray(ft, dtype=np.float64)
    out = (fn > 0) & (np.abs(ft) >= mu * fn * (1.0 - eps))
    if bonded is not None:
        out &= ~np.asarray(bonded, bool)
    return out


def love_weber_stress(contacts, wall_contacts, position: np.ndarray, volume: float) -> np.ndarray:
    """σ_ab = (1/V) Σ_p Σ_c (x_c − x_p)_a f_b (tension positive). Grain contacts: a pair (i, j)
    shares its contact point, so their two terms add to −l ⊗ f with l = x_i − x_j and f the
    force on i (f_n along the normal from j to i, f_t along ẑ × n). ``contacts``,
    ``wall_contacts``: the tables of :mod:`gkin.core.frame` (``Contacts``, ``WallContacts``)."""
    pair = contacts.pair
    n, fn, ft = contacts.normal, contacts.fn, contacts.ft
    t = np.column_stack([-n[:, 1], n[:, 0]])
    f = fn[:, None] * n + ft[:, None] * t  # force on pair[:,0] by pair[:,1]
    l = position[pair[:, 0]] - position[pair[:, 1]]  # branch from j to i
    s = -np.einsum("ka,kb->ab", l, f)
    g = wall_contacts.grain
    if len(g):
        nw = wall_contacts.normal
        tw = np.column_stack([-nw[:, 1], nw[:, 0]])
        fw = wall_contacts.fn[:, None] * nw + wall_contacts.ft[:, None] * tw
        r = wall_contacts.point - position[g]
        s += np.einsum("ka,kb->ab", r, fw)
    return s / volume


def rest_measures(velocity, spin, mass, radius) -> tuple[float, float]:
    """(|Σ m v| / Σ m, sqrt(⟨(ω R)²⟩)) of the grains, m/s (the module docstring): in the lab frame,
    so a sample drifting with its lateral walls is not at rest; R the (circumscribed) radius."""
    v = np.asarray(velocity, dtype=np.float64).reshape(-1, 2)
    m = np.asarray(mass, dtype=np.float64)
    w = np.asarray(spin, dtype=np.float64) * np.asarray(radius, dtype=np.float64)
    if len(m) == 0:
        return 0.0, 0.0
    drift = float(np.linalg.norm((m[:, None] * v).sum(axis=0)) / m.sum())
    return drift, float(np.sqrt(np.mean(w * w)))
