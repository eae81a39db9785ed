"""Falk & Langer's D²min as a gkin strain estimator with a per-grain field (see README.md)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from gkin.analysis import StrainEstimator, best_fit, hookimpl

__version__ = "0.1.0"


def _pairs(x, cutoff):
    p = cKDTree(x).query_pairs(cutoff, output_type="ndarray")
    return p.astype(np.int64).reshape(-1, 2)


MAX_CONDITION = 1e4  # as gkin's best fit: a grain whose neighbours are nearly collinear has no fit


def local_fits(positions, displacements, cutoff: float):
    """Per grain: (J (N,2,2), D²min (N,), neighbour count (N,)); vectorised over pairs.

    J = I + G, G the least-squares gradient of the neighbours' relative displacements
    du = u_j − u_i against their separations d = x_j − x_i (G = Σ du⊗d (Σ d⊗d)⁻¹), and D²min the
    residual Σ |du − G d|² summed pair by pair: not Σ|d + du|² − tr(X Y⁻¹ Xᵀ), a difference of
    two sums of the size of |d|² that leaves ~1e-16 |d|² of rounding, larger than the residual
    itself over small increments. A grain with fewer than 3 neighbours within the cutoff, or
    whose neighbour vectors are nearly collinear (condition number of Σ d⊗d above
    MAX_CONDITION), has no local fit: its J and D²min are NaN and the other grains are
    unaffected."""
    x = np.asarray(positions, dtype=float)
    u = np.asarray(displacements, dtype=float)
    n = len(x)
    p = _pairs(x, cutoff)
    # both directions: i sees j and j sees i
    i = np.concatenate([p[:, 0], p[:, 1]])
    j = np.concatenate([p[:, 1], p[:, 0]])
    da = x[j] - x[i]
    du = u[j] - u[i]
    Z = np.zeros((n, 2, 2))
    Y = np.zeros((n, 2, 2))
    for a in range(2):  # 2×2 components: four bincounts each, no loop over grains or pairs
        for b in range(2):
            Z[:, a, b] = np.bincount(i, weights=du[:, a] * da[:, b], minlength=n)
            Y[:, a, b] = np.bincount(i, weights=da[:, a] * da[:, b], minlength=n)
    count = np.bincount(i, minlength=n)
    ev = np.linalg.eigvalsh(Y)  # (N,2), ascending
    with np.errstate(divide="ignore", invalid="ignore"):
        ok = (count >= 3) & (ev[:, 0] > 0) & (ev[:, 1] <= MAX_CONDITION * ev[:, 0])
    G = np.full((n, 2, 2), np.nan)
    G[ok] = Z[ok] @ np.linalg.inv(Y[ok])
    res = du - np.einsum("kab,kb->ka", G[i], da)  # each pair's non-affine part (NaN for no fit)
    d2 = np.bincount(i, weights=np.sum(res * res, axis=1), minlength=n)
    return np.eye(2) + G, np.where(ok, d2, np.nan), count


def _cutoff(inc, c):
    return c * 2.0 * float(np.mean(inc.radius))


def d2min_field(inc, cutoff: float = 2.5):
    """Per grain D²min (m²), cutoff in mean diameters."""
    return local_fits(inc.position, inc.displacement, _cutoff(inc, cutoff))[1]


def global_fit(inc, cutoff: float = 2.5):
    p = _pairs(inc.position, _cutoff(inc, cutoff))
    l = inc.position[p[:, 1]] - inc.position[p[:, 0]]
    dl = inc.displacement[p[:, 1]] - inc.displacement[p[:, 0]]
    return best_fit(l, dl)


D2MIN = StrainEstimator(
    "d2min",
    frame=global_fit,
    per_grain=d2min_field,
    params={"cutoff": 2.5},
    version="3",  # 3: the residual direct
    doc="Falk & Langer D²min: best affine fit within cutoff × D_mean; per-grain D²min (m², NaN without a local fit)",
)


@hookimpl
def gkin_strain_estimators():
    return [D2MIN]
