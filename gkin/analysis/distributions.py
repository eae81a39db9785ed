"""Local strain versus branch orientation (Figs. 3, 6, 7) and the uniform-strain prediction (eq. 9).

For pairs with branch l (frame a) and local variable δl over an increment:
local normal strain δl·n/|l| and shear strain δl·t/|l|, n = l/|l|, t = e₃ × n = (−n_y, n_x),
binned by the orientation θ of l in [0°, 180°) from the x axis (default 36 bins of 5°), with
count, mean and (population) standard deviation per bin.

Continuum curves of a gradient δa at orientation θ: n·δa·n and t·δa·n (for the ``boundary``
estimator δa = δε; an estimator that sees a rotation ω adds ω to the shear curve, as the local
shear of any affine field does).
Uniform-strain prediction, eq. 9: δl = δε l for each pair, binned the same way; against a
reference that sees the sample's rigid rotation (``sample``, ``interior``) the affine field
δl = δa l, δa = δε + ω (:func:`affine_prediction`; the same as eq. 9 for the walls' diagonal δa,
and the same normal component for any δa): a rotation of the whole sample is not a departure of
the grains from the continuum.

Discrepancy D between the local field and the continuum's, over the non-empty bins b:
D = sqrt(Σ_b [(m_n,b − u_n,b)² + (m_t,b − u_t,b)²] / Σ_b [u_n,b² + u_t,b²]),
m_b the bin's mean local strain and u_b the eq. 9 prediction's mean over the *same pairs* (the
paper's comparison: both are means over the pairs of an orientation); 0 when every pair's δl is
the continuum's, 1 when the error is as large as the continuum's field itself; D_n the same over
the normal component alone. Not the curves at the bin centres: a bin's pairs do not sit at its
centre, and for an exactly affine field that alone gives D ≈ 0.002–0.008 on random packings and
0.05 on a lattice, a floor under the material's own discrepancy (tests/analysis/test_analysis.py).
"""

from __future__ import annotations

import numpy as np


def orientation(l) -> np.ndarray:
    """Orientation of branches in [0, π) from the x axis."""
    l = np.asarray(l, dtype=float)
    return np.mod(np.arctan2(l[:, 1], l[:, 0]), np.pi)


def bin_centres(bins: int = 36) -> np.ndarray:
    """Bin centres in degrees."""
    return (np.arange(bins) + 0.5) * 180.0 / bins


def local_strains(l, dl) -> tuple[np.ndarray, np.ndarray]:
    l = np.asarray(l, dtype=float)
    dl = np.asarray(dl, dtype=float)
    length = np.linalg.norm(l, axis=1)
    n = l / length[:, None]
    t = np.column_stack([-n[:, 1], n[:, 0]])
    return np.sum(dl * n, axis=1) / length, np.sum(dl * t, axis=1) / length


def _binned(idx, values, bins):
    count = np.bincount(idx, minlength=bins).astype(float)
    s = np.bincount(idx, weights=values, minlength=bins)
    s2 = np.bincount(idx, weights=values * values, minlength=bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(count > 0, s / count, np.nan)
        var = np.where(count > 0, s2 / count - mean * mean, np.nan)
    return count, mean, np.sqrt(np.clip(var, 0.0, None))


class Branches:
    """The geometry of a set of branches l, binned by orientation once: length, unit normal n and
    tangent t, bin of each, and the bin means of cos²θ, sin²θ and sin θ cos θ, from which the
    affine prediction of any gradient follows without going over the pairs again
    (:func:`prediction_curves`)."""

    def __init__(self, l, bins: int = 36):
        l = np.asarray(l, dtype=float).reshape(-1, 2)
        self.bins = bins
        self.length = np.sqrt(l[:, 0] * l[:, 0] + l[:, 1] * l[:, 1])
        with np.errstate(invalid="ignore", divide="ignore"):
            self.n = l / self.length[:, None]
        self.t = np.column_stack([-self.n[:, 1], self.n[:, 0]])
        theta = np.mod(np.arctan2(l[:, 1], l[:, 0]), np.pi)
        self.idx = np.minimum((theta / np.pi * bins).astype(np.int64), bins - 1)
        self.count = np.bincount(self.idx, minlength=bins).astype(float)
        c, s = self.n[:, 0], self.n[:, 1]
        with np.errstate(invalid="ignore", divide="ignore"):
            self.c2, self.s2, self.sc = (
                np.where(self.count > 0, np.bincount(self.idx, weights=w, minlength=bins) / self.count, np.nan)
                for w in (c * c, s * s, s * c)
            )

    def distribution(self, dl) -> dict[str, np.ndarray]:
        """:func:`orientation_distribution` of the local variables ``dl`` of these branches."""
        dl = np.asarray(dl, dtype=float).reshape(-1, 2)
        normal = np.sum(dl * self.n, axis=1) / self.length
        shear = np.sum(dl * self.t, axis=1) / self.length
        count, nm, ns = _binned(self.idx, normal, self.bins)
        _, sm, ss = _binned(self.idx, shear, self.bins)
        return {
            "orientation_deg": bin_centres(self.bins),
            "count": count,
            "normal_mean": nm,
            "normal_std": ns,
            "shear_mean": sm,
            "shear_std": ss,
        }

    def prediction(self, grad) -> dict[str, np.ndarray]:
        """The bin means of the affine prediction δa l (:func:`prediction_curves`): per pair
        n·δa·n = a_xx c² + (a_xy + a_yx) s c + a_yy s² and t·δa·n = a_yx c² − a_xy s² + (a_yy − a_xx) s c,
        so their bin means are those of c², s², s c, combined."""
        a = np.asarray(grad, dtype=float)
        return {
            "normal": a[0, 0] * self.c2 + (a[0, 1] + a[1, 0]) * self.sc + a[1, 1] * self.s2,
            "shear": a[1, 0] * self.c2 - a[0, 1] * self.s2 + (a[1, 1] - a[0, 0]) * self.sc,
        }


def orientation_distribution(l, dl, bins: int = 36) -> dict[str, np.ndarray]:
    """Count, mean and std of the local normal and shear strains per orientation bin."""
    return Branches(l, bins).distribution(dl)


def continuum_curves(grad, bins: int = 36) -> dict[str, np.ndarray]:
    """n·δa·n and t·δa·n at the bin centres."""
    th = np.radians(bin_centres(bins))
    n = np.column_stack([np.cos(th), np.sin(th)])
    t = np.column_stack([-n[:, 1], n[:, 0]])
    A = np.asarray(grad, dtype=float)
    An = n @ A.T
    return {"normal": np.sum(n * An, axis=1), "shear": np.sum(t * An, axis=1)}


def uniform_strain_prediction(l, grad) -> np.ndarray:
    """Eq. 9: δl = δε l per pair, δε = sym(δa)."""
    A = np.asarray(grad, dtype=float)
    eps = 0.5 * (A + A.T)
    return np.asarray(l, dtype=float) @ eps.T


def affine_prediction(l, grad) -> np.ndarray:
    """δl = δa l per pair: the affine field of the full gradient (eq. 9 plus its rotation)."""
    return np.asarray(l, dtype=float) @ np.asarray(grad, dtype=float).T


def prediction_curves(l, grad, bins: int = 36) -> dict[str, np.ndarray]:
    """The affine prediction δa l of ``grad`` for the pairs of branches ``l`` (eq. 9 for a
    symmetric δa: :func:`affine_prediction`), binned as :func:`orientation_distribution` bins
    their local field: {"normal", "shear"} bin means, the curves :func:`discrepancy` compares a
    local field with."""
    return Branches(l, bins).prediction(grad)


def discrepancy(dist: dict, curves: dict, components=("normal", "shear")) -> float:
    """D (module docstring) of the binned local field ``dist`` from ``curves``, the prediction
    binned over the same pairs (:func:`prediction_curves`), over the given components (default
    both; ``("normal",)``: the compressive/extensive field alone, the paper's criterion for
    r ≤ 2.3 D_m)."""
    ok = dist["count"] > 0
    if not ok.any():
        return float("nan")
    num = sum(np.sum((dist[f"{c}_mean"][ok] - curves[c][ok]) ** 2) for c in components)
    den = sum(np.sum(curves[c][ok] ** 2) for c in components)
    return float(np.sqrt(num / den)) if den > 0 else float("nan")
