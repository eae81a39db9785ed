"""Falk & Langer's D²min as a gkin strain estimator with a per-grain field (see README.md)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from gkin.analysis import StrainEstimator, best_fit, hookimpl

__version__ = "0.1.0"


def _pairs(x, cutoff):
    p = cKDTree(x).query_pairs(cutoff, output_type="ndarray")
    return p.astype(np.int64).reshape(-1, 2)


def local_fits(positions, displacements, cutoff: float):
    """Per grain: (J (N,2,2), D²min (N,), neighbour count (N,)); vectorised over pairs."""
    x = np.asarray(positions, dtype=float)
    u = np.asarray(displacements, dtype=float)
    n = len(x)
    p = _pairs(x, cutoff)
    # both directions: i sees j and j sees i
    i = np.concatenate([p[:, 0], p[:, 1]])
    j = np.concatenate([p[:, 1], p[:, 0]])
    da = x[j] - x[i]
    db = da + u[j] - u[i]
    X = np.zeros((n, 2, 2))
    Y = np.zeros((n, 2, 2))
    for a in range(2):  # 2×2 components: four bincounts each, no loop over grains or pairs
        for b in range(2):
            X[:, a, b] = np.bincount(i, weights=db[:, a] * da[:, b], minlength=n)
            Y[:, a, b] = np.bincount(i, weights=da[:, a] * da[:, b], minlength=n)
    count = np.bincount(i, minlength=n)
    sb = np.bincount(i, weights=np.sum(db * db, axis=1), minlength=n)
    ok = count >= 3
    J = np.full((n, 2, 2), np.nan)
    d2 = np.full(n, np.nan)
    Yinv = np.linalg.inv(Y[ok])
    J[ok] = X[ok] @ Yinv
    d2[ok] = sb[ok] - np.einsum("nab,nbc,nac->n", X[ok], Yinv, X[ok])
    return J, np.maximum(d2, 0.0), count


def _cutoff(inc, c):
    return c * 2.0 * float(np.mean(inc.radius))


def d2min_field(inc, c: float = 2.5):
    return local_fits(inc.position, inc.displacement, _cutoff(inc, c))[1]


def global_fit(inc, c: float = 2.5):
    p = _pairs(inc.position, _cutoff(inc, c))
    l = inc.position[p[:, 1]] - inc.position[p[:, 0]]
    dl = inc.displacement[p[:, 1]] - inc.displacement[p[:, 0]]
    return best_fit(l, dl)


D2MIN = StrainEstimator(
    "d2min", frame=lambda inc: global_fit(inc, 2.5), per_grain=lambda inc: d2min_field(inc, 2.5),
    params={"cutoff": 2.5}, doc="Falk & Langer D²min: best affine fit within 2.5 D_mean; per-grain D²min (m²)",
)


@hookimpl
def gkin_strain_estimators():
    return [D2MIN]
