"""The contract every neighbour definition, local variable and strain estimator must meet.

Plugin authors call these from their own tests, as scikit-learn's ``check_estimator``::

    from gkin.testing import check_strain_estimator
    def test_my_estimator():
        check_strain_estimator(my_plugin.MY_ESTIMATOR)

Checks (each raises ``AssertionError`` naming what failed):

- estimators: an affine displacement field δu = A x (any 2×2 A, with or without a rigid rotation)
  on a random packing → the gradient A (pair estimators from the ``centres`` variable on Delaunay
  pairs; frame estimators from the increment), exact to ``tolerance`` (1e-10) relative — pass a
  larger ``tolerance`` for an estimator exact only on isotropic fabrics;
  rigid motion (translation + rotation) → zero strain; permuting the pairs → the same result;
  output shape (2, 2) and finite.
- local variables: shape (M, 2); a rigid translation gives δl = 0 (centres) and a uniform
  displacement field gives δl independent of the pair order; swapping the ends of a pair
  changes the sign.
- neighbour definitions: (M, 2) integer pairs, n < m, unique, indices in range; independent of
  the order of the grains (relabelled grains give the relabelled pairs).
"""

from __future__ import annotations

import numpy as np

from gkin.analysis.increment import Increment

def random_packing(n: int = 400, seed: int = 0, d_min: float = 1.8e-3, d_max: float = 2.2e-3):
    """n non-overlapping disks (positions, radii) with a statistically isotropic second-order
    fabric: a triangular lattice of spacing 1.15 d_max, turned by a random angle, each centre
    jittered (at most (spacing − d_max)/(2√2) per axis) and given a uniform random diameter."""
    rng = np.random.default_rng(seed)
    a = 1.15 * d_max
    cols = int(np.ceil(np.sqrt(n * 2 / np.sqrt(3))))
    rows = int(np.ceil(n / cols))
    i, j = np.meshgrid(np.arange(cols), np.arange(rows))
    x = (i + 0.5 * (j % 2)) * a
    y = j * a * np.sqrt(3) / 2
    pts = np.column_stack([x.ravel(), y.ravel()])[:n]
    jitter = (a - d_max) / (2 * np.sqrt(2))
    pts = pts + rng.uniform(-jitter, jitter, size=pts.shape)
    th = rng.uniform(0, np.pi)
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    return pts @ R.T, rng.uniform(d_min / 2, d_max / 2, size=len(pts))


def affine_increment(positions, radii, A, rotation: float = 0.0, translation=(0.0, 0.0),
                     contacts: dict | None = None) -> Increment:
    """An increment whose displacement field is δu = A x + t, every grain also turning by
    ``rotation`` (a rigid rotation of the grains adds nothing to the centres' field), over a
    unit duration at constant velocity δu and spin ``rotation``."""
    x = np.asarray(positions, dtype=float)
    A = np.asarray(A, dtype=float)
    u = x @ A.T + np.asarray(translation)
    lo, hi = x.min(axis=0), x.max(axis=0)
    walls_a = np.array([lo[0], hi[0], lo[1], hi[1]])
    corners = np.array([[lo[0], lo[1]], [hi[0], hi[1]]])
    moved = corners + corners @ A.T
    walls_b = np.array([moved[0, 0], moved[1, 0], moved[0, 1], moved[1, 1]])
    # over a unit duration, at constant velocity and spin
    return Increment(run_id="synthetic", a=0, b=1, position=x, displacement=u,
                     rotation=np.full(len(x), rotation), radius=np.asarray(radii, dtype=float),
                     contacts=contacts or {}, walls_a=walls_a, walls_b=walls_b,
                     velocity=u.copy(), spin=np.full(len(x), rotation), duration=1.0)


def _estimate(est, inc, pairs=None):
    from gkin.analysis.neighbours import delaunay_pairs
    from gkin.analysis.variables import centres

    if est.pairs is None:
        return np.asarray(est.from_frame(inc), dtype=float)
    p = delaunay_pairs(inc.position) if pairs is None else pairs
    return np.asarray(est.from_pairs(inc.branches(p), centres(inc, p)), dtype=float)


def check_strain_estimator(est, *, tolerance: float = 1e-10, diagonal_only: bool = False,
                           seed: int = 0) -> None:
    """The estimator contract (pair estimators are fed Delaunay pairs and the ``centres``
    variable). An estimator that returns a symmetric gradient is compared on the strain, one
    that reports a rotation on the full gradient. ``diagonal_only``: the estimator only sees
    normal strains (e.g. from axis-aligned walls); ``tolerance``: relative, for estimators that
    are exact only on isotropic fabrics."""
    x, r = random_packing(300, seed)
    rng = np.random.default_rng(seed + 1)
    D = np.diag(rng.normal(scale=1e-3, size=2))
    S = rng.normal(scale=1e-3, size=(2, 2))
    S = 0.5 * (S + S.T)
    W = np.array([[0.0, -1e-3], [1e-3, 0.0]])
    cases = [(D, "diagonal strain")] if diagonal_only else [(D, "diagonal strain"), (S, "pure strain"),
                                                            (S + W, "strain with a rigid rotation")]
    for A, label in cases:
        inc = affine_increment(x, r, A, rotation=W[1, 0])
        g = _estimate(est, inc)
        assert g.shape == (2, 2), f"{est.name}: gradient of shape {g.shape}, expected (2, 2)"
        assert np.all(np.isfinite(g)), f"{est.name}: gradient not finite"
        symmetric = np.allclose(g, g.T, rtol=0, atol=1e-12 * np.abs(g).max())
        target = 0.5 * (A + A.T) if symmetric else A
        got = 0.5 * (g + g.T) if symmetric else g
        err = np.abs(got - target).max() / np.abs(A).max()
        assert err <= tolerance, f"{est.name}: affine field ({label}) recovered with relative error {err:.2e} > {tolerance:g}"
        if est.pairs is not None:
            from gkin.analysis.neighbours import delaunay_pairs

            p = delaunay_pairs(x)
            perm = rng.permutation(len(p))
            g2 = _estimate(est, inc, p[perm])
            assert np.allclose(g, g2, rtol=1e-10, atol=1e-18), f"{est.name}: depends on the order of the pairs"
    # rigid motion → zero strain
    M = np.zeros((2, 2)) if diagonal_only else W
    inc = affine_increment(x, r, M, rotation=M[1, 0], translation=(3e-4, -2e-4))
    g = _estimate(est, inc)
    strain = 0.5 * (g + g.T)
    scale = max(np.abs(M).max(), 1e-3)
    assert np.abs(strain).max() <= max(tolerance, 1e-10) * scale, \
        f"{est.name}: rigid motion gives strain {strain.tolist()}"


def check_local_variable(var, *, seed: int = 0) -> None:
    """Shapes; rigid translation → δl = 0; swapping the ends of each pair flips the sign."""
    from gkin.analysis.neighbours import delaunay_pairs

    x, r = random_packing(200, seed)
    p = delaunay_pairs(x)
    contacts = None
    if var.contacts_only:
        # make every Delaunay pair a "contact" with its point at the middle of the branch
        l = x[p[:, 1]] - x[p[:, 0]]
        contacts = {"pair": p.astype(np.int32), "point": x[p[:, 0]] + 0.5 * l,
                    "normal": -l / np.linalg.norm(l, axis=1)[:, None]}
    inc = affine_increment(x, r, np.zeros((2, 2)), translation=(1e-4, 2e-4), contacts=contacts)
    dl = np.asarray(var.evaluate(inc, p))
    assert dl.shape == (len(p), 2), f"{var.name}: output of shape {dl.shape}, expected {(len(p), 2)}"
    assert np.abs(dl).max() <= 1e-15, f"{var.name}: a rigid translation gives δl ≠ 0"
    rng = np.random.default_rng(seed)
    inc = affine_increment(x, r, rng.normal(scale=1e-3, size=(2, 2)), rotation=0.0, contacts=contacts)
    dl = np.asarray(var.evaluate(inc, p))
    flipped = np.asarray(var.evaluate(inc, p[:, ::-1]))
    assert np.allclose(flipped, -dl, rtol=1e-12, atol=1e-18), f"{var.name}: swapping n and m must flip δl"


def check_neighbour_definition(nd, *, seed: int = 0) -> None:
    """(M, 2) unique pairs n < m within range; relabelling grains relabels the pairs."""
    x, r = random_packing(300, seed)
    contacts = None
    if nd.contacts:
        from gkin.analysis.neighbours import distance_pairs

        p = distance_pairs(x, r, 0.4)
        contacts = {"pair": p.astype(np.int32)}
    inc = affine_increment(x, r, np.zeros((2, 2)), contacts=contacts)
    p = np.asarray(nd.find(inc))
    assert p.ndim == 2 and p.shape[1] == 2, f"{nd.name}: pairs of shape {p.shape}, expected (M, 2)"
    assert np.issubdtype(p.dtype, np.integer), f"{nd.name}: pairs must be integers"
    assert np.all(p[:, 0] < p[:, 1]), f"{nd.name}: pairs must have n < m"
    assert len(np.unique(p, axis=0)) == len(p), f"{nd.name}: a pair is listed twice"
    assert p.min() >= 0 and p.max() < len(x), f"{nd.name}: index out of range"
    if nd.contacts:
        return
    perm = np.random.default_rng(seed).permutation(len(x))  # grain k of the relabelled set is perm[k]
    inc2 = affine_increment(x[perm], r[perm], np.zeros((2, 2)))
    p2 = np.asarray(nd.find(inc2))
    back = np.sort(perm[p2], axis=1)
    a = {tuple(q) for q in p.tolist()}
    b = {tuple(q) for q in back.tolist()}
    assert a == b, f"{nd.name}: depends on the order of the grains ({len(a ^ b)} pairs differ)"
