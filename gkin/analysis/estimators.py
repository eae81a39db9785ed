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
- ``boundary``: from the walls, the paper's continuum reference: δa = diag(ΔW/W_a, ΔH/H_a).
  Frictionless axis-aligned walls see normal strains only: a shear of the interior (ε_xy ≠ 0, a
  shear band) is invisible to them.
- ``sample``: the least-squares affine fit of every centre's displacement over the increment,
  δu_i ≈ δa x_i + c: δa = (Σ δũ ⊗ x̃)(Σ x̃ ⊗ x̃)⁻¹ with x̃, δũ the deviations from the grains'
  means (unweighted: each grain one point). The full tensor (ε_xy and the sample's rigid
  rotation included): the continuum the sample itself follows.
- ``interior``: the same fit over the grains farther than ``INTERIOR_MARGIN`` = 2 D_max from
  every wall at frame a (D_max the largest grain diameter): the continuum away from the walls'
  own disturbance. These three are the continuum *references* every distribution is compared
  with (:mod:`gkin.analysis.evaluate`).
- ``bagi`` (Bagi 1996): the area average over the Delaunay triangulation of the centres of the
  gradient of the piecewise-linear interpolation of the displacements, δa = (1/A) Σ_T A_T ∇u_T,
  over the triangles that are local arrays (below). Over the whole triangulation that is
  (1/A) ∮ u ⊗ n ds around its convex hull, Bagi's boundary integral; with the slivers and long
  hull triangles removed it is the same integral around the kept triangles' union, which has
  holes where slivers were: no longer the hull's boundary integral, but still exact for any
  affine field (every triangle's gradient is the field's).
- ``local_array``: the gradient of each Delaunay triangle (Section 3.4), returned per triangle
  with its area; its area-weighted mean is ``bagi``.

Local arrays are the Delaunay triangles of the centres that are not slivers: a triangle is kept
when its quality q = 4√3 A / (a² + b² + c²) (1 equilateral, 0 flat) is at least
``MIN_TRIANGLE_QUALITY`` = 0.1 (a flat triangle of three touching disks at 170° has q ≈ 0.1) and,
grain radii known, each edge is at most ``MAX_EDGE_FACTOR`` = 2 times the sum of its grains'
radii (the convex hull's long boundary triangles are not local arrays).

Refusals (``ValueError`` with the reason): pair estimators need branches of non-zero length;
``best_fit`` needs branches that span the plane — the condition number of Σ l ⊗ l at most
``MAX_CONDITION`` = 1e4 (nearly collinear branches make the fit a division by noise).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import Delaunay

from gkin.analysis.items import StrainEstimator
from gkin.analysis.plugins import hookimpl

DIM = 2
MAX_CONDITION = 1e4
MIN_TRIANGLE_QUALITY = 0.1
MAX_EDGE_FACTOR = 2.0
INTERIOR_MARGIN = 2.0  # × D_max from every wall


def _branches(name, l, dl):
    l = np.asarray(l, dtype=float).reshape(-1, 2)
    dl = np.asarray(dl, dtype=float).reshape(-1, 2)
    if len(l) != len(dl):
        raise ValueError(f"{name}: {len(l)} branches but {len(dl)} local variables")
    zero = np.sum(l * l, axis=1) == 0.0
    if zero.any():
        raise ValueError(f"{name}: {int(zero.sum())} of {len(l)} branches have zero length (coincident centres)")
    return l, dl


def condition_number(l) -> float:
    """λ_max / λ_min of Σ l ⊗ l (inf when the branches are collinear)."""
    ev = np.linalg.eigvalsh(np.asarray(l, dtype=float).T @ np.asarray(l, dtype=float))
    return float(ev[-1] / ev[0]) if ev[0] > 0 else float("inf")


def best_fit(l, dl) -> np.ndarray:
    l, dl = _branches("best_fit", l, dl)
    if len(l) < 2:
        raise ValueError(f"best_fit: needs at least 2 non-parallel branches, got {len(l)}")
    cond = condition_number(l)
    if not cond <= MAX_CONDITION:
        raise ValueError(
            f"best_fit: the {len(l)} branches are nearly collinear (condition number of "
            f"Σ l⊗l = {cond:.2g} > {MAX_CONDITION:g}): the fit is undetermined"
        )
    H = l.T @ l
    B = dl.T @ l
    return np.linalg.solve(H.T, B.T).T  # B H⁻¹


def isotropic(l, dl) -> np.ndarray:
    l, dl = _branches("isotropic", l, dl)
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


def affine_fit(positions, displacements, mask=None) -> np.ndarray:
    """The gradient δa of the least-squares affine fit δu ≈ δa x + c of the displacements of the
    grains in ``mask`` (default: all): δa = (Σ δũ ⊗ x̃)(Σ x̃ ⊗ x̃)⁻¹, deviations from the means
    (the module docstring's ``sample``)."""
    x = np.asarray(positions, dtype=float).reshape(-1, 2)
    u = np.asarray(displacements, dtype=float).reshape(-1, 2)
    if mask is not None:
        x, u = x[mask], u[mask]
    if len(x) < 3:
        raise ValueError(f"affine fit: needs at least 3 grains, got {len(x)}")
    xt, ut = x - x.mean(axis=0), u - u.mean(axis=0)
    H = xt.T @ xt
    cond = condition_number(xt)
    if not cond <= MAX_CONDITION:
        raise ValueError(f"affine fit: the {len(x)} centres are nearly collinear (condition number {cond:.2g})")
    return np.linalg.solve(H.T, (ut.T @ xt).T).T


def sample(inc) -> np.ndarray:
    """The continuum the whole sample follows: :func:`affine_fit` of every centre."""
    return affine_fit(inc.position, inc.displacement)


def interior_grains(inc, margin: float = INTERIOR_MARGIN) -> np.ndarray:
    """Mask (N,) of the grains whose centre is farther than ``margin`` D_max from every wall at
    frame a (D_max = 2 max R)."""
    x, w = inc.position, inc.walls_a
    gap = margin * 2.0 * float(np.max(inc.radius))
    return (x[:, 0] - w[0] > gap) & (w[1] - x[:, 0] > gap) & (x[:, 1] - w[2] > gap) & (w[3] - x[:, 1] > gap)


def interior(inc) -> np.ndarray:
    """The continuum away from the walls: :func:`affine_fit` of the :func:`interior_grains`."""
    return affine_fit(inc.position, inc.displacement, interior_grains(inc))


def local_arrays(positions, radii=None):
    """The Delaunay triangles of the centres that are local arrays (see the module docstring):
    (simplices (T,3), areas (T,), quality (T,)), slivers and over-long edges removed."""
    x = np.asarray(positions, dtype=float)
    s = Delaunay(x).simplices
    e1 = x[s[:, 1]] - x[s[:, 0]]
    e2 = x[s[:, 2]] - x[s[:, 0]]
    e3 = x[s[:, 2]] - x[s[:, 1]]
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    sq = [np.sum(e * e, axis=1) for e in (e1, e2, e3)]
    quality = 4.0 * np.sqrt(3.0) * area / (sq[0] + sq[1] + sq[2])
    keep = quality >= MIN_TRIANGLE_QUALITY
    if radii is not None:
        r = np.asarray(radii, dtype=float)
        for (i, j), e2sq in zip(((0, 1), (0, 2), (1, 2)), sq):
            keep &= e2sq <= (MAX_EDGE_FACTOR * (r[s[:, i]] + r[s[:, j]])) ** 2
    return s[keep], area[keep], quality[keep]


def triangle_gradients(positions, displacements, radii=None):
    """Per local array (Delaunay triangle, slivers out): (simplices (T,3), areas (T,),
    gradients (T,2,2)) of the linear interpolation of the displacements, ∇u E = δU with E the
    triangle's edge vectors from its first vertex as columns."""
    x = np.asarray(positions, dtype=float)
    u = np.asarray(displacements, dtype=float)
    s, area, _ = local_arrays(x, radii)
    if len(s) == 0:
        raise ValueError("local_array: no Delaunay triangle is a local array (all slivers)")
    E = np.stack([x[s[:, 1]] - x[s[:, 0]], x[s[:, 2]] - x[s[:, 0]]], axis=2)  # columns are edges
    du = np.stack([u[s[:, 1]] - u[s[:, 0]], u[s[:, 2]] - u[s[:, 0]]], axis=2)
    return s, area, du @ np.linalg.inv(E)


def bagi(positions, displacements, radii=None) -> np.ndarray:
    """Area-weighted mean of the local arrays' gradients (Bagi 1996)."""
    _, area, grad = triangle_gradients(positions, displacements, radii)
    return np.einsum("t,tij->ij", area, grad) / area.sum()


@hookimpl
def gkin_strain_estimators():
    return [
        StrainEstimator(
            "best_fit",
            pairs=best_fit,
            weights=lambda l: np.ones(len(l)),
            doc="eqs. 2–6: least-squares fit of δa to δl",
        ),
        StrainEstimator(
            "isotropic",
            pairs=isotropic,
            affine_error=0.1,
            symmetric=True,
            doc="eq. 7, l₀² = mean squared branch length: exact on isotropic fabrics only",
        ),
        StrainEstimator(
            "boundary",
            frame=boundary,
            diagonal_only=True,
            doc="from the walls: diag(ΔW/W, ΔH/H) (the paper's continuum reference)",
        ),
        StrainEstimator(
            "sample",
            frame=sample,
            doc="least-squares affine fit of every centre's displacement (full tensor: a reference)",
        ),
        StrainEstimator(
            "interior",
            frame=interior,
            doc="the same fit over the grains farther than 2 D_max from every wall (a reference)",
        ),
        StrainEstimator(
            "bagi",
            frame=lambda inc: bagi(inc.position, inc.displacement, inc.radius),
            version="2",
            doc="Bagi 1996: area average over the local arrays (Delaunay, slivers out)",
        ),
        StrainEstimator(
            "local_array",
            frame=lambda inc: bagi(inc.position, inc.displacement, inc.radius),
            per_triangle=lambda inc: triangle_gradients(inc.position, inc.displacement, inc.radius),
            version="3",  # 3: its triangles' grains and gradients stored too
            doc="Section 3.4: strain of each local array; value = their area-weighted mean",
        ),
    ]
