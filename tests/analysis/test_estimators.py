"""Estimators on non-affine fields with known answers, and what they refuse (issue 11).

Each test is built so that a plausible wrong formula fails it: Bagi without area weights,
eq. 7 with l₀ = mean |l|, eq. 9 or the per-triangle gradients off by a transpose, slivers kept.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import Delaunay

from gkin import testing
from gkin.analysis import (
    bagi,
    best_fit,
    continuum_curves,
    delaunay_pairs,
    isotropic,
    orientation_distribution,
    triangle_gradients,
)
from gkin.analysis.distributions import bin_centres, uniform_strain_prediction
from gkin.analysis.estimators import MAX_EDGE_FACTOR, MIN_TRIANGLE_QUALITY, condition_number, local_arrays


def _graded_grid(n=9):
    """Nodes of [0,1]² graded in x (x_i = (i/n)², dense near x = 0), uniform in y."""
    xs = (np.arange(n + 1) / n) ** 2
    ys = np.arange(n + 1) / n
    X, Y = np.meshgrid(xs, ys)
    return np.column_stack([X.ravel(), Y.ravel()])


def test_bagi_is_the_area_weighted_mean_on_a_non_affine_field():
    """u = (x², 0) on [0,1]²: the area average of the interpolant's gradient is
    (1/A) ∮ u_x n_x ds = 1 (u_x = 1 on x = 1, 0 on x = 0) whatever the triangles; the plain
    mean of the triangles' gradients (≈ 2 x̄ over triangles crowded near x = 0) is not."""
    x = _graded_grid()
    u = np.column_stack([x[:, 0] ** 2, np.zeros(len(x))])
    s, area, grad = triangle_gradients(x, u)
    assert len(np.unique(s)) == len(x) and np.isclose(area.sum(), 1.0)  # every node, the whole square
    g = bagi(x, u)
    np.testing.assert_allclose(g, [[1.0, 0.0], [0.0, 0.0]], atol=1e-12)
    assert abs(grad[:, 0, 0].mean() - 1.0) > 0.2  # the unweighted mean is far off: the weights matter


def test_per_triangle_gradient_by_hand():
    # triangle (0,0), (2,0), (0,1); u(x) = G x with G = [[a, c], [b, d]] at the vertices
    a, b, c, d = 1e-3, -2e-3, 5e-4, 3e-3
    x = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 1.0]])
    u = np.array([[0.0, 0.0], [2 * a, 2 * b], [c, d]])
    s, area, grad = triangle_gradients(x, u)
    assert len(s) == 1 and np.isclose(area[0], 1.0)
    np.testing.assert_allclose(grad[0], [[a, c], [b, d]], rtol=1e-13)


def _isotropic_star(lengths=(1e-3, 3e-3), n_dir=16):
    """Branches at n_dir evenly spaced orientations over [0, 2π), each at every length."""
    th = 2 * np.pi * np.arange(n_dir) / n_dir
    n = np.column_stack([np.cos(th), np.sin(th)])
    return np.concatenate([L * n for L in lengths])


def test_isotropic_estimator_uses_the_rms_branch_length():
    """Eq. 7 on branches of two lengths (1 and 3 mm), isotropic directions, δl = E l: the
    estimate is sym(E) exactly with l₀² = ⟨|l|²⟩ (5 mm²); with l₀ = mean |l| (4 mm²) it would
    be 25 % too large."""
    l = _isotropic_star()
    E = np.array([[2e-3, 7e-4], [-3e-4, -1e-3]])
    eps = isotropic(l, l @ E.T)
    np.testing.assert_allclose(eps, 0.5 * (E + E.T), rtol=1e-12, atol=1e-18)
    mean_len_sq = np.mean(np.linalg.norm(l, axis=1)) ** 2
    rms_sq = np.mean(np.sum(l * l, axis=1))
    assert abs(rms_sq / mean_len_sq - 1) > 0.2  # the wrong l₀ would fail the assertion above


def test_uniform_strain_prediction_against_its_closed_form():
    """Eq. 9: for branches at the bin centres, the binned δl = δε l gives
    normal n·δε·n = ε_xx cos²θ + ε_yy sin²θ + 2 ε_xy sinθ cosθ and
    shear t·δε·n = (ε_yy − ε_xx) sinθ cosθ + ε_xy (cos²θ − sin²θ); the rotation part of δa
    is not in eq. 9."""
    bins = 36
    th = np.radians(bin_centres(bins))
    l = 2e-3 * np.column_stack([np.cos(th), np.sin(th)])
    exx, eyy, exy, w = 1e-3, -2.5e-3, 4e-4, 7e-4
    grad = np.array([[exx, exy - w], [exy + w, eyy]])
    d = orientation_distribution(l, uniform_strain_prediction(l, grad), bins)
    c, s = np.cos(th), np.sin(th)
    np.testing.assert_allclose(d["normal_mean"], exx * c**2 + eyy * s**2 + 2 * exy * s * c, rtol=1e-10, atol=1e-16)
    np.testing.assert_allclose(d["shear_mean"], (eyy - exx) * s * c + exy * (c**2 - s**2), rtol=1e-10, atol=1e-16)
    # the continuum's shear curve of the full gradient carries the rotation ω
    np.testing.assert_allclose(continuum_curves(grad, bins)["shear"], d["shear_mean"] + w, rtol=1e-10, atol=1e-16)


def test_best_fit_refuses_nearly_collinear_branches():
    rng = np.random.default_rng(0)
    l = np.column_stack([rng.uniform(1e-3, 2e-3, 50), rng.normal(scale=1e-7, size=50)])
    E = np.array([[2e-4, 0.0], [0.0, -1e-4]])
    dl = l @ E.T + rng.normal(scale=1e-9, size=l.shape)
    assert condition_number(l) > 1e4
    with pytest.raises(ValueError, match="nearly collinear"):
        best_fit(l, dl)
    with pytest.raises(ValueError, match="at least 2"):
        best_fit(l[:1], dl[:1])


@pytest.mark.parametrize("estimator", [best_fit, isotropic])
def test_zero_length_branches_are_refused(estimator):
    l = _isotropic_star()
    l[3] = 0.0
    with pytest.raises(ValueError, match="zero length"):
        estimator(l, np.zeros_like(l))


def test_local_arrays_drop_slivers_and_long_hull_triangles():
    x, r = testing.random_packing(400, seed=5)
    tri = Delaunay(x)
    s, area, quality = local_arrays(x, r)
    assert len(s) < len(tri.simplices)  # the ragged boundary's slivers are out
    assert quality.min() >= MIN_TRIANGLE_QUALITY
    edges = [x[s[:, i]] - x[s[:, j]] for i, j in ((0, 1), (0, 2), (1, 2))]
    sums = [r[s[:, i]] + r[s[:, j]] for i, j in ((0, 1), (0, 2), (1, 2))]
    assert all(np.all(np.linalg.norm(e, axis=1) <= MAX_EDGE_FACTOR * q + 1e-15) for e, q in zip(edges, sums))
    # a flat triangle of three near-collinear centres is not a local array
    flat = np.array([[0.0, 0.0], [2e-3, 0.0], [1e-3, 5e-5]])
    with pytest.raises(ValueError, match="no Delaunay triangle"):
        triangle_gradients(flat, np.zeros_like(flat))


def test_delaunay_neighbours_exclude_the_long_hull_edges():
    x, r = testing.random_packing(400, seed=5)
    keep = np.ones(len(x), bool)
    keep[np.argsort(x[:, 0] + x[:, 1])[:60]] = False  # cut a corner: a concave notch in the boundary
    x, r = x[keep], r[keep]
    every = delaunay_pairs(x)
    pairs = delaunay_pairs(x, r)
    length = np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1)
    assert np.all(length <= MAX_EDGE_FACTOR * (r[pairs[:, 0]] + r[pairs[:, 1]]))
    every_len = np.linalg.norm(x[every[:, 1]] - x[every[:, 0]], axis=1)
    assert every_len.max() > 4 * (2 * r.max())  # the unfiltered triangulation bridges the notch
    assert len(pairs) < len(every)
