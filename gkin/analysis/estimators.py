"""Strain estimators: the displacement gradient δa (2×2) of an increment; δε = sym(δa).

Pair estimators (take branches l and local variables δl of one neighbour definition):
- ``best_fit``, eqs. 2–6 (Chang 1994 modified by Cambou et al. 2000): δa minimises
  S = Σ_k |δa l_k − δl_k|², so δa = (Σ δl ⊗ l)(Σ l ⊗ l)⁻¹, i.e. δa_ij = (1/N)(Σ δl_i l_n) G'_nj with
  G' = H'⁻¹, H'_rq = (1/N) Σ l_r l_q.
- ``isotropic``, eq. 7: H' replaced by its isotropic form (l₀²/d) δ with **l₀² = ⟨|l|²⟩, the mean
  squared branch length**: δε = d/(2 N l₀²) Σ (δl ⊗ l + l ⊗ δl), d = 2. The paper's printed
  prefactor 1/(2 d l₀² N) is the same expression in 2D with its l₀ = half the branch length
  (the radius of equal disks in contact); with l₀ so defined the two coincide. Returned as a
  symmetric gradient (the isotropic form carries no rotation).

Frame estimators (need no pairs):
- ``boundary``: from the walls, the continuum reference: δa = diag(ΔW/W_a, ΔH/H_a).
- ``bagi`` (Bagi 1996): the area average over the Delaunay triangulation of the centres of the
  gradient of the piecewise-linear interpolation of the displacements, δa = (1/A) Σ_T A_T ∇u_T
  (= (1/A) ∮ u ⊗ n ds over the triangulated domain: exact for any affine field).
- ``local_array``: the gradient of each Delaunay triangle (Section 3.4), returned per triangle
  with its area; its area average is ``bagi``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import Delaunay

from gkin.analysis.items import StrainEstimator
from gkin.analysis.plugins import hookimpl

DIM = 2


def best_fit(l, dl) -> np.ndarray:
    l = np.asarray(l, dtype=float)
    dl = np.asarray(dl, dtype=float)
    if len(l) < 2:
        raise ValueError("best_fit: needs at least 2 non-parallel branches")
    H = l.T @ l
    B = dl.T @ l
    return np.linalg.solve(H.T, B.T).T  # B H⁻¹


def isotropic(l, dl) -> np.ndarray:
    l = np.asarray(l, dtype=float)
    dl = np.asarray(dl, dtype=float)
    n = len(l)
    if n == 0:
        raise ValueError("isotropic: needs at least one branch")
    l0sq = float(np.mean(np.sum(l * l, axis=1)))
    s = dl.T @ l
    return DIM / (2.0 * n * l0sq) * (s + s.T)


def boundary(inc) -> np.ndarray:
    wa, wb = inc.walls_a, inc.walls_b
    Wa, Ha = wa[1] - wa[0], wa[3] - wa[2]
    Wb, Hb = wb[1] - wb[0], wb[3] - wb[2]
    return np.diag([(Wb - Wa) / Wa, (Hb - Ha) / Ha])


def triangle_gradients(positions, displacements):
    """Per Delaunay triangle: (simplices (T,3), areas (T,), gradients (T,2,2))."""
    x = np.asarray(positions, dtype=float)
    u = np.asarray(displacements, dtype=float)
    tri = Delaunay(x)
    s = tri.simplices
    e1 = x[s[:, 1]] - x[s[:, 0]]
    e2 = x[s[:, 2]] - x[s[:, 0]]
    E = np.stack([e1, e2], axis=2)  # columns are edges: (T,2,2)
    du = np.stack([u[s[:, 1]] - u[s[:, 0]], u[s[:, 2]] - u[s[:, 0]]], axis=2)
    det = E[:, 0, 0] * E[:, 1, 1] - E[:, 0, 1] * E[:, 1, 0]
    area = 0.5 * np.abs(det)
    keep = area > 1e-14 * np.max(area)
    grad = du[keep] @ np.linalg.inv(E[keep])  # ∇u E = du
    return s[keep], area[keep], grad


def bagi(positions, displacements) -> np.ndarray:
    _, area, grad = triangle_gradients(positions, displacements)
    return np.einsum("t,tij->ij", area, grad) / area.sum()


@hookimpl
def gkin_strain_estimators():
    return [
        StrainEstimator("best_fit", pairs=best_fit, doc="eqs. 2–6: least-squares fit of δa to δl"),
        StrainEstimator("isotropic", pairs=isotropic, doc="eq. 7, l₀² = mean squared branch length"),
        StrainEstimator("boundary", frame=boundary, doc="from the walls (continuum reference)"),
        StrainEstimator("bagi", frame=lambda inc: bagi(inc.position, inc.displacement),
                        doc="Bagi 1996: area average over the Delaunay triangulation"),
        StrainEstimator("local_array", frame=lambda inc: bagi(inc.position, inc.displacement),
                        per_triangle=lambda inc: triangle_gradients(inc.position, inc.displacement),
                        doc="Section 3.4: strain of each Delaunay triangle; value = its area average"),
    ]
