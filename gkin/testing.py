"""The conformance kit: the contract every neighbour definition, local variable and strain
estimator must meet, checked on closed-form cases.

Plugin authors call these from their own tests, as scikit-learn's ``check_estimator``; the
one-liner runs every check on every item a plugin module registers::

    import my_plugin
    from gkin.testing import parametrize_with_checks

    @parametrize_with_checks(my_plugin, references={"gabriel": my_brute_force_gabriel})
    def test_gkin_contract(item, check):
        check(item)

Checks (every check of an item runs; one ``AssertionError`` lists each that failed, naming the
item; what an item is held to is what it declares, docs/plugins.md):

- local variables: shape (M, 2); a rigid translation gives δl = 0; swapping the ends of a pair
  flips the sign; an affine field δu = A x with grains that do not turn gives δl = A l (any
  relative displacement of points of rigid grains does); the same field with random finite
  rotations of every grain (up to ±0.5 rad) gives what the item declares in ``rotations``: a
  preset (none: A l; ``contact_point``: eq. 1 with R(δθ); ``contact_point_linear``: eq. 1 to
  first order) or a callable ``rotations(inc, pairs)`` giving the expected δl, with contact
  points placed unevenly along the branch so that r_m ≠ r_n; and two hand-built two-disk cases
  state the conventions (m relative to n; a turn of m about its own centre).
- neighbour definitions: (M, 2) integer pairs, n < m, unique, in range; the same pairs after
  relabelling the grains, translating, rotating and (``scale_invariant``) scaling the packing;
  equal to a brute-force reference: the item's declared ``reference(positions, radii,
  **params)``, or one given; a one-line warning when there is none.
- strain estimators: an affine field (diagonal, pure strain, with a rigid rotation) on a random
  isotropic packing → the gradient A within the item's declared ``affine_error`` (1e-10 for an
  exact one; pair estimators get the ``centres`` variable on Delaunay pairs), compared in full
  unless it declares ``symmetric`` (a strain) or ``diagonal_only``; rigid motion → zero strain
  and the rotation itself; a pairs estimator declaring ``weights`` → on a field that is not
  affine, the weighted least-squares fit (:func:`weighted_fit`); the pairs' order does not
  matter; (2, 2) and finite; ``per_grain`` (N,) with at least 90 % finite values,
  ``per_triangle`` (simplices, positive areas, finite gradients; each triangle's gradient A
  when the estimator is exact).

Helpers for authors: :func:`random_packing`, :func:`amorphous_packing` (neighbour definitions are
checked on it: every distance occurs), :func:`affine_increment` (per-grain rotations),
:func:`synthetic_store` (a small valid store written without an engine, for end-to-end tests of
``gkin analyze`` in a second); ``canonical_pairs``, ``cross_e3`` and ``rotate_minus_identity``
are in :mod:`gkin.analysis`.
"""

from __future__ import annotations

import warnings
from contextlib import contextmanager

import numpy as np

from gkin.analysis.increment import Increment
from gkin.analysis.neighbours import canonical_pairs, delaunay_pairs
from gkin.analysis.variables import centres, cross_e3, rotate_minus_identity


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


def amorphous_packing(n: int = 300, seed: int = 0, d_min: float = 1.8e-3, d_max: float = 2.2e-3, fraction: float = 0.5):
    """n non-overlapping disks (positions, radii) placed at random (random sequential addition
    in a square at solid ``fraction``, in batches: a candidate is kept when it overlaps no grain
    placed and no earlier candidate of its batch): every centre distance occurs, unlike a
    lattice's, so a definition by distance (a shell) finds pairs at any radius."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    r_all = rng.uniform(d_min / 2, d_max / 2, size=n)
    side = np.sqrt(np.pi * np.sum(r_all**2) / fraction)
    x, r = np.zeros((0, 2)), np.zeros(0)
    while len(x) < n:
        m = 2 * (n - len(x)) + 8
        c = rng.uniform(d_max / 2, side - d_max / 2, size=(m, 2))
        rc = rng.uniform(d_min / 2, d_max / 2, size=m)
        ok = np.ones(m, bool)
        if len(x):
            k = min(8, len(x))
            d, j = cKDTree(x).query(c, k=k)
            d, j = d.reshape(m, k), j.reshape(m, k)
            ok &= np.all(d > rc[:, None] + r[j], axis=1)
        pairs = cKDTree(c).query_pairs(d_max, output_type="ndarray")
        if len(pairs):
            clash = np.linalg.norm(c[pairs[:, 0]] - c[pairs[:, 1]], axis=1) <= rc[pairs[:, 0]] + rc[pairs[:, 1]]
            ok[np.max(pairs[clash], axis=1)] = False  # the later of two clashing candidates
        keep = np.flatnonzero(ok)[: n - len(x)]
        x, r = np.vstack([x, c[keep]]), np.concatenate([r, rc[keep]])
    return x, r


def affine_increment(
    positions, radii, A, rotation: float = 0.0, translation=(0.0, 0.0), contacts: dict | None = None, rotations=None
) -> Increment:
    """An increment whose displacement field is δu = A x + t, every grain also turning by
    ``rotation`` (or by its own ``rotations[i]``; a rotation of the grains adds nothing to the
    centres' field), over a unit duration at constant velocity δu and spin δθ."""
    x = np.asarray(positions, dtype=float)
    A = np.asarray(A, dtype=float)
    u = x @ A.T + np.asarray(translation)
    theta = np.full(len(x), float(rotation)) if rotations is None else np.asarray(rotations, dtype=float)
    if theta.shape != (len(x),):
        raise ValueError(f"rotations: shape {theta.shape}, must be ({len(x)},)")
    lo, hi = x.min(axis=0), x.max(axis=0)
    walls_a = np.array([lo[0], hi[0], lo[1], hi[1]])
    corners = np.array([[lo[0], lo[1]], [hi[0], hi[1]]])
    moved = corners + corners @ A.T
    walls_b = np.array([moved[0, 0], moved[1, 0], moved[0, 1], moved[1, 1]])
    return Increment(
        run_id="synthetic",
        a=0,
        b=1,
        position=x,
        displacement=u,
        rotation=theta,
        radius=np.asarray(radii, dtype=float),
        contacts=contacts or {},
        walls_a=walls_a,
        walls_b=walls_b,
        velocity=u.copy(),
        spin=theta.copy(),
        duration=1.0,
    )


def branch_contacts(positions, radii, pairs) -> dict:
    """Contacts on ``pairs`` with their point on the branch at R_n/(R_n + R_m) from n (so that
    the lever arms r_n and r_m differ), normal from m to n."""
    x, r = np.asarray(positions, float), np.asarray(radii, float)
    p = canonical_pairs(pairs)
    l = x[p[:, 1]] - x[p[:, 0]]
    f = (r[p[:, 0]] / (r[p[:, 0]] + r[p[:, 1]]))[:, None]
    return {"pair": p.astype(np.int32), "point": x[p[:, 0]] + f * l, "normal": -l / np.linalg.norm(l, axis=1)[:, None]}


class _Checks:
    """Runs each named check of one item to its end: a failure is recorded, not raised, so that
    one failure does not hide the others; :meth:`done` raises one AssertionError listing them."""

    def __init__(self, name: str):
        self.name = name
        self.failed: list[str] = []

    @contextmanager
    def check(self, what: str):
        try:
            yield
        except AssertionError as e:
            self.failed.append(f"[{what}] {e}")
        except Exception as e:  # the item raised: that is its failure, the other checks go on
            self.failed.append(f"[{what}] {self.name} raised {type(e).__name__}: {e}")

    def done(self) -> None:
        if self.failed:
            n = len(self.failed)
            raise AssertionError(f"{self.name}: {n} check{'s' if n > 1 else ''} failed\n- " + "\n- ".join(self.failed))


def expected_local(inc, pairs, rotations) -> np.ndarray:
    """What a variable declaring ``rotations`` must give on ``pairs`` of ``inc`` (module
    docstring): a preset's formula, or the declared callable's ``rotations(inc, pairs)``."""
    if callable(rotations):
        return np.asarray(rotations(inc, np.asarray(pairs)), dtype=float)
    p = np.asarray(pairs, dtype=np.int64)
    n, m = p[:, 0], p[:, 1]
    out = centres(inc, p)
    if rotations == "none":
        return out
    index = {(min(a, b), max(a, b)): i for i, (a, b) in enumerate(np.asarray(inc.contacts["pair"]).tolist())}
    pt = np.asarray(inc.contacts["point"], dtype=float)[[index[(min(a, b), max(a, b))] for a, b in p.tolist()]]
    r_m, r_n = pt - inc.position[m], pt - inc.position[n]
    th = inc.rotation
    moved = rotate_minus_identity if rotations == "contact_point" else cross_e3
    return out + moved(th[m], r_m) - moved(th[n], r_n)


def _estimate(est, inc, pairs=None):
    if est.pairs is None:
        return np.asarray(est.from_frame(inc), dtype=float)
    p = delaunay_pairs(inc.position) if pairs is None else pairs
    return np.asarray(est.from_pairs(inc.branches(p), centres(inc, p)), dtype=float)


def weighted_fit(l, dl, w) -> np.ndarray:
    """The weighted least-squares gradient: δa minimising Σ_k w_k |δa l_k − δl_k|², i.e.
    (Σ w δl ⊗ l)(Σ w l ⊗ l)⁻¹ (eqs. 2–6 with weights): the kit's own answer for an estimator
    that declares ``weights``."""
    l, dl, w = np.asarray(l, float), np.asarray(dl, float), np.asarray(w, float)
    return np.einsum("k,ki,kj->ij", w, dl, l) @ np.linalg.inv(np.einsum("k,ki,kj->ij", w, l, l))


def check_strain_estimator(
    est, *, tolerance: float | None = None, diagonal_only: bool | None = None, seed: int = 0
) -> None:
    """The estimator contract (pair estimators are fed Delaunay pairs and the ``centres``
    variable), every check run and the failures listed together. The full gradient is compared
    unless the item declares ``symmetric`` (it returns the strain only) or ``diagonal_only``;
    ``affine_error`` (relative; 0 = exact, checked to 1e-10) is its declared error on affine
    fields. Off the affine path: a rotation-only field gives zero strain and, in full, the
    rotation; a pairs estimator declaring ``weights`` is compared with the weighted least-squares
    fit (:func:`weighted_fit`) on a field that is not affine (one that does not, and is not
    declared approximate by ``affine_error``, is warned about). The arguments override the
    declarations."""
    if tolerance is None:
        tolerance = max(float(getattr(est, "affine_error", 0.0)), 1e-10)
    if diagonal_only is None:
        diagonal_only = bool(getattr(est, "diagonal_only", False))
    strain_only = diagonal_only or bool(getattr(est, "symmetric", False))
    c = _Checks(est.name)
    x, r = random_packing(300, seed)
    rng = np.random.default_rng(seed + 1)
    D = np.diag(rng.normal(scale=1e-3, size=2))
    S = rng.normal(scale=1e-3, size=(2, 2))
    S = 0.5 * (S + S.T)
    W = np.array([[0.0, -1e-3], [1e-3, 0.0]])
    cases = (
        [(D, "diagonal strain")]
        if diagonal_only
        else [(D, "diagonal strain"), (S, "pure strain"), (S + W, "strain with a rigid rotation")]
    )

    def compared(g, target) -> float:
        """The relative error of g against target: in full, or of the symmetric parts."""
        if strain_only:
            g, target = 0.5 * (g + g.T), 0.5 * (target + target.T)
        return float(np.abs(g - target).max() / np.abs(target).max())

    for A, label in cases:
        with c.check(f"affine field: {label}"):
            inc = affine_increment(x, r, A, rotation=W[1, 0])
            g = _estimate(est, inc)
            assert g.shape == (2, 2), f"{est.name}: gradient of shape {g.shape}, expected (2, 2)"
            assert np.all(np.isfinite(g)), f"{est.name}: gradient not finite"
            err = compared(g, A)
            whole = "its symmetric part" if strain_only else "the full gradient (declare symmetric=True for a strain)"
            assert err <= tolerance, (
                f"{est.name}: affine field ({label}) recovered with relative error {err:.2e} > {tolerance:g} on {whole}"
            )
            if est.pairs is not None:
                p = delaunay_pairs(x)
                perm = rng.permutation(len(p))
                g2 = _estimate(est, inc, p[perm])
                assert np.allclose(g, g2, rtol=1e-10, atol=1e-18), f"{est.name}: depends on the order of the pairs"
            _check_fields(est, inc, A, exact=tolerance <= 1e-10)
    with c.check("rigid motion"):
        M = np.zeros((2, 2)) if diagonal_only else W
        inc = affine_increment(x, r, M, rotation=M[1, 0], translation=(3e-4, -2e-4))
        g = _estimate(est, inc)
        strain = 0.5 * (g + g.T)
        scale = max(np.abs(M).max(), 1e-3)
        assert np.abs(strain).max() <= max(tolerance, 1e-10) * scale, (
            f"{est.name}: rigid motion gives strain {strain.tolist()}"
        )
        if not strain_only:
            spin = 0.5 * (g[1, 0] - g[0, 1])
            assert abs(spin - W[1, 0]) <= max(tolerance, 1e-10) * abs(W[1, 0]), (
                f"{est.name}: a rigid rotation by {W[1, 0]:g} rad gives a rotation of {spin:g}"
            )
    weights = getattr(est, "weights", None)
    if est.pairs is not None and weights is not None:
        with c.check("not affine: the declared weights' least squares"):
            p = delaunay_pairs(x)
            l = x[p[:, 1]] - x[p[:, 0]]
            A = S + W
            dl = l @ A.T + rng.normal(scale=1e-3, size=l.shape) * np.linalg.norm(l, axis=1)[:, None]
            g = np.asarray(est.from_pairs(l, dl), dtype=float)
            want = weighted_fit(l, dl, weights(l))
            err = compared(g, want)
            assert err <= 1e-9, (
                f"{est.name}: on a field that is not affine, {err:.2e} from the least-squares fit its "
                "declared weights give (gkin.testing.weighted_fit)"
            )
    elif est.pairs is not None and not getattr(est, "affine_error", 0.0):
        warnings.warn(
            f"{est.name}: declares no weights=, so it is checked on affine fields only (where every "
            "weighted least-squares fit is exact)",
            stacklevel=2,
        )
    c.done()


def _check_fields(est, inc, A, exact: bool) -> None:
    n = inc.n
    if est.per_grain is not None:
        f = np.asarray(est.grain_field(inc))
        assert f.shape == (n,), f"{est.name}: per_grain of shape {f.shape}, expected ({n},)"
        assert np.issubdtype(f.dtype, np.floating), f"{est.name}: per_grain must be floats (NaN where undefined)"
        assert np.mean(np.isfinite(f)) >= 0.9, (
            f"{est.name}: per_grain undefined for {np.mean(~np.isfinite(f)):.0%} of grains"
        )
    if est.per_triangle is not None:
        out = est.triangle_field(inc)
        assert isinstance(out, tuple) and len(out) == 3, (
            f"{est.name}: per_triangle must return (simplices, areas, gradients)"
        )
        simp, area, grad = (np.asarray(a) for a in out)
        t = len(simp)
        assert simp.shape == (t, 3) and np.issubdtype(simp.dtype, np.integer), (
            f"{est.name}: per_triangle simplices of shape {simp.shape}, expected (T, 3) integers"
        )
        assert t > 0 and simp.min() >= 0 and simp.max() < n, f"{est.name}: per_triangle simplices out of range"
        assert area.shape == (t,) and np.all(np.isfinite(area)) and np.all(area > 0), (
            f"{est.name}: per_triangle areas must be (T,) positive"
        )
        assert grad.shape == (t, 2, 2) and np.all(np.isfinite(grad)), (
            f"{est.name}: per_triangle gradients of shape {grad.shape}, expected (T, 2, 2) finite"
        )
        if exact:
            err = np.abs(grad - A).max() / np.abs(A).max()
            assert err <= 1e-8, f"{est.name}: a triangle of an affine field has gradient off by {err:.2e}"


def check_local_variable(var, *, seed: int = 0) -> None:
    """The local-variable contract (module docstring), against the item's declared
    ``rotations`` (a preset or a callable); every check runs, the failures are listed together."""
    kind = getattr(var, "rotations", "none")
    x, r = random_packing(200, seed)
    p = delaunay_pairs(x)
    contacts = branch_contacts(x, r, p)  # every Delaunay pair a contact (only contact variables use them)
    name = var.name
    c = _Checks(name)
    rng = np.random.default_rng(seed)
    A = rng.normal(scale=1e-3, size=(2, 2))
    with c.check("rigid translation"):
        inc = affine_increment(x, r, np.zeros((2, 2)), translation=(1e-4, 2e-4), contacts=contacts)
        dl = np.asarray(var.evaluate(inc, p))
        assert dl.shape == (len(p), 2), f"{name}: output of shape {dl.shape}, expected {(len(p), 2)}"
        assert np.all(np.isfinite(dl)), f"{name}: output not finite"
        assert np.abs(dl).max() <= 1e-15, f"{name}: a rigid translation gives δl ≠ 0"
    inc = affine_increment(x, r, A, contacts=contacts)
    with c.check("affine field, no rotation"):
        dl = np.asarray(var.evaluate(inc, p))
        l = inc.branches(p)
        err = np.abs(dl - l @ A.T).max() / np.abs(l @ A.T).max()
        assert err <= 1e-9, (
            f"{name}: grains moving affinely without turning must give δl = A·l (relative error {err:.2e})"
        )
    with c.check("swapped ends"):
        dl = np.asarray(var.evaluate(inc, p))
        flipped = np.asarray(var.evaluate(inc, p[:, ::-1]))
        assert np.allclose(flipped, -dl, rtol=1e-12, atol=1e-18), f"{name}: swapping n and m must flip δl"
    what = "the declared callable" if callable(kind) else repr(kind)
    with c.check("finite rotations of every grain"):
        theta = rng.uniform(-0.5, 0.5, size=len(x))
        inc = affine_increment(x, r, A, rotations=theta, contacts=contacts)
        dl = np.asarray(var.evaluate(inc, p))
        want = expected_local(inc, p, kind)
        err = np.abs(dl - want).max() / np.abs(want).max()
        assert err <= 1e-9, (
            f"{name}: with turning grains δl is not what rotations = {what} means "
            f"(relative error {err:.2e}; see gkin.testing.expected_local)"
        )
    # two disks in contact, radius R: n at the origin, m at (2R, 0), the contact point at (R, 0)
    R = 1e-3
    x2, r2 = np.array([[0.0, 0.0], [2 * R, 0.0]]), np.array([R, R])
    c2 = branch_contacts(x2, r2, np.array([[0, 1]]))
    pair = np.array([[0, 1]])

    def two_disks(u, th):
        return Increment(
            run_id="two-disks",
            a=0,
            b=1,
            position=x2,
            displacement=u,
            rotation=th,
            radius=r2,
            contacts=c2,
            velocity=u.copy(),
            spin=th.copy(),
            duration=1.0,
        )

    with c.check("m relative to n"):
        u = np.array([[0.0, 0.0], [0.0, 1e-4]])  # m moves up, nothing turns: m relative to n is +y
        got = np.asarray(var.evaluate(two_disks(u, np.zeros(2)), pair))[0]
        assert np.allclose(got, [0.0, 1e-4], rtol=1e-12, atol=1e-18), (
            f"{name}: m = 1 moving by (0, 1e-4) relative to n = 0 must give δl = (0, 1e-4), got {got.tolist()}"
        )
    with c.check("m turning about its own centre"):
        inc2 = two_disks(np.zeros((2, 2)), np.array([0.0, np.pi / 2]))  # m turns a quarter counter-clockwise
        got = np.asarray(var.evaluate(inc2, pair))[0]
        if callable(kind):
            want = expected_local(inc2, pair, kind)[0]
        else:
            want = {"none": [0.0, 0.0], "contact_point": [R, -R], "contact_point_linear": [0.0, -R * np.pi / 2]}[kind]
        assert np.allclose(got, want, rtol=1e-9, atol=1e-15), (
            f"{name}: m turning by +90° about its centre (the contact point (R, 0) moving, as a point "
            f"of m, to (2R, −R)): rotations = {what} gives {np.asarray(want).tolist()}, got {got.tolist()}"
        )
    c.done()


def _same_pairs(name: str, what: str, a, b) -> None:
    sa = {tuple(q) for q in np.asarray(a).tolist()}
    sb = {tuple(q) for q in np.asarray(b).tolist()}
    assert sa == sb, f"{name}: {what} ({len(sa ^ sb)} of {len(sa | sb)} pairs differ)"


def check_neighbour_definition(nd, *, reference=None, scale_invariant: bool = True, seed: int = 0) -> None:
    """The neighbour-definition contract (module docstring), every check run and the failures
    listed together. ``reference(positions, radii)``: a brute-force statement of the definition,
    compared pair for pair; by default the item's declared ``reference`` (with its params), and
    a one-line warning when there is none (only the invariances are then checked).
    ``scale_invariant``: the definition is stated relative to the grains' sizes (scaling
    positions and radii together keeps the pairs)."""
    x, r = amorphous_packing(300, seed)  # every distance occurs (a lattice's shells can be empty)
    contacts = None
    if nd.contacts:
        from gkin.analysis.neighbours import distance_pairs

        contacts = {"pair": distance_pairs(x, r, 0.4)[:, ::-1].astype(np.int32)}  # stored in either orientation
    inc = affine_increment(x, r, np.zeros((2, 2)), contacts=contacts)
    p = np.asarray(nd.find(inc))
    name = nd.name
    c = _Checks(name)
    with c.check("pairs"):
        assert p.ndim == 2 and p.shape[1] == 2, f"{name}: pairs of shape {p.shape}, expected (M, 2)"
        assert np.issubdtype(p.dtype, np.integer), f"{name}: pairs must be integers"
        assert len(p) > 0, f"{name}: no pairs in a dense packing of {len(x)} grains"
        assert np.all(p[:, 0] < p[:, 1]), f"{name}: pairs must have n < m"
        assert len(np.unique(p, axis=0)) == len(p), f"{name}: a pair is listed twice"
        assert p.min() >= 0 and p.max() < len(x), f"{name}: index out of range"
    if nd.contacts:
        with c.check("the stored contacts"):
            _same_pairs(name, "not the stored contacts of frame a", p, canonical_pairs(contacts["pair"]))
        c.done()
        return
    declared = getattr(nd, "reference", None)
    if reference is None and declared is not None:

        def reference(positions, radii):
            return declared(positions, radii, **nd.params)

    if reference is not None:
        with c.check("the brute-force reference"):
            _same_pairs(name, "differs from the reference", p, canonical_pairs(reference(x, r)))
    else:
        warnings.warn(
            f"{name}: no reference= declared or given, so its pairs are checked for invariances only",
            stacklevel=2,
        )
    rng = np.random.default_rng(seed)
    with c.check("relabelled grains"):
        perm = rng.permutation(len(x))  # grain k of the relabelled set is perm[k]
        p2 = np.asarray(nd.find(affine_increment(x[perm], r[perm], np.zeros((2, 2)))))
        _same_pairs(name, "depends on the order of the grains", p, np.sort(perm[p2], axis=1))
    with c.check("translated"):
        t = rng.uniform(-1.0, 1.0, 2)
        _same_pairs(
            name, "changes when the packing is translated", p, nd.find(affine_increment(x + t, r, np.zeros((2, 2))))
        )
    with c.check("rotated"):
        a = rng.uniform(0, 2 * np.pi)
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        _same_pairs(
            name, "changes when the packing is rotated", p, nd.find(affine_increment(x @ rot.T, r, np.zeros((2, 2))))
        )
    if scale_invariant:
        with c.check("scaled"):
            _same_pairs(
                name,
                "changes when positions and radii are scaled together (pass scale_invariant=False "
                "for a definition in absolute lengths)",
                p,
                nd.find(affine_increment(3.7 * x, 3.7 * r, np.zeros((2, 2)))),
            )
    c.done()


def _items_of(plugin) -> list:
    """The items a plugin module (or a list of items) registers, by calling its hook functions."""
    import inspect

    from gkin.analysis.items import LocalVariable, NeighbourDefinition, RunAnalysis, StrainEstimator
    from gkin.version import __version__

    if isinstance(plugin, (list, tuple)):
        return list(plugin)
    out = []
    for hook in ("gkin_neighbour_definitions", "gkin_local_variables", "gkin_strain_estimators", "gkin_run_analyses"):
        f = getattr(plugin, hook, None)
        if f is None:
            continue
        got = f(gkin_version=__version__) if "gkin_version" in inspect.signature(f).parameters else f()
        out.extend(got or [])
    return [i for i in out if isinstance(i, (LocalVariable, NeighbourDefinition, StrainEstimator, RunAnalysis))]


def checks_for(item, references: dict | None = None, scale_invariant: dict | None = None):
    """The check that applies to ``item`` (a callable of the item), or None for a run analysis."""
    from functools import partial

    from gkin.analysis.items import LocalVariable, NeighbourDefinition, StrainEstimator

    if isinstance(item, NeighbourDefinition):
        return partial(
            check_neighbour_definition,
            reference=(references or {}).get(item.name),
            scale_invariant=(scale_invariant or {}).get(item.name, True),
        )
    if isinstance(item, LocalVariable):
        return check_local_variable
    if isinstance(item, StrainEstimator):
        return check_strain_estimator
    return None


def parametrize_with_checks(plugin, *, references: dict | None = None, scale_invariant: dict | None = None):
    """``pytest.mark.parametrize("item, check", …)`` over every item of ``plugin`` (a module with
    hook functions, or a list of items) that the kit checks, one test id per item
    (``kind:label``); ``references`` maps a neighbour definition's name to its brute-force
    reference, ``scale_invariant`` a name to False for definitions in absolute lengths."""
    import pytest

    cases = [(it, chk) for it in _items_of(plugin) if (chk := checks_for(it, references, scale_invariant)) is not None]
    ids = [f"{type(it).__name__}:{it.label}" for it, _ in cases]
    return pytest.mark.parametrize("item, check", cases, ids=ids)


def synthetic_store(
    path, *, n_grains: int = 120, n_frames: int = 3, A=None, rotation: float = 0.02, seed: int = 0, shape: str = "disk"
) -> tuple[str, str]:
    """Write a small valid store without running an engine; returns (path, run id).

    One complete run (``synthetic``-marked parameters of a Tab. I-like configuration with
    ``n_grains``): a :func:`random_packing` whose grains follow the affine field δu = A x per frame
    (default: 0.1 % axial compression, 0.05 % lateral extension), each also turning by its own
    random multiple of ``rotation`` rad per frame; contacts on the Delaunay pairs closer than
    1.35 (R_n + R_m) (declared: the jittered lattice's grains do not touch), their points as
    :func:`branch_contacts`, unit normal forces; walls on the
    packing's bounding box. Every array a real run has is there, with its manifest, so
    ``gkin analyze``, ``gkin verify`` and ``gkin report`` run on it in about a second.
    ``shape="polygon"``: the grains are regular hexagons inscribed in their radius."""
    from gkin.core import config as config_mod
    from gkin.core.frame import Contacts, Frame, WallContacts
    from gkin.store import open_store

    cfg = config_mod.from_dict({"seed": seed, "sample": {"n_grains": n_grains}})
    x0, r = random_packing(n_grains, seed)
    rng = np.random.default_rng(seed)
    A = np.array([[5e-4, 0.0], [0.0, -1e-3]]) if A is None else np.asarray(A, dtype=float)
    spin = rotation * rng.uniform(-1.0, 1.0, n_grains)
    s = cfg.sample
    mass = s.density * np.pi * r**2 * s.thickness
    grains = {"radius": r, "mass": mass, "inertia": 0.5 * mass * r**2, "shape": np.zeros(n_grains, np.int8)}
    if shape == "polygon":
        t = rng.uniform(0, np.pi / 3, n_grains)[:, None] + np.arange(6)[None, :] * np.pi / 3
        grains.update(
            shape=np.ones(n_grains, np.int8),
            n_vertices=np.full(n_grains, 6),
            vertices=np.stack([r[:, None] * np.cos(t), r[:, None] * np.sin(t)], axis=-1),
        )
    elif shape != "disk":
        raise ValueError(f"shape = {shape!r}: must be 'disk' or 'polygon'")
    lo, hi = (x0 - r[:, None]).min(axis=0), (x0 + r[:, None]).max(axis=0)
    W0, H0 = hi - lo
    store = open_store(str(path))
    run_id = "synthetic" + f"{seed:03d}"[-3:]
    w = store.create_run(
        run_id, {"params": {**cfg.physics_dict(), "synthetic": True}, "engine": "dem", "parent": None, "error": None}
    )
    w.begin(
        grains,
        {
            "width": float(W0),
            "height": float(H0),
            "step": 0,
            "region": [float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])],
        },
    )
    pairs = delaunay_pairs(x0)
    pairs = pairs[np.linalg.norm(x0[pairs[:, 1]] - x0[pairs[:, 0]], axis=1) <= 1.35 * (r[pairs[:, 0]] + r[pairs[:, 1]])]
    for k in range(n_frames):
        F = np.eye(2) + k * A
        x = lo + (x0 - lo) @ F.T
        walls = np.array([lo[0], lo[0] + F[0, 0] * W0, lo[1], lo[1] + F[1, 1] * H0])
        c = branch_contacts(x, r, pairs)
        m = len(c["pair"])
        strain = np.diag([F[0, 0] - 1.0, F[1, 1] - 1.0])
        frame = Frame(
            time=float(k),
            step=k,
            axial_strain=-float(strain[1, 1]),
            strain=strain,
            stress=np.zeros((2, 2)),
            stress_love=np.zeros((2, 2)),
            walls=walls,
            wall_velocity=np.zeros(4),
            wall_force=np.zeros(4),
            position=x,
            velocity=(x0 - lo) @ A.T,
            rotation=k * spin,
            spin=spin.copy(),
            contacts=Contacts(
                pair=c["pair"],
                point=c["point"],
                normal=c["normal"],
                fn=np.ones(m),
                ft=np.zeros(m),
                sliding=np.zeros(m, bool),
                slipping=np.zeros(m, bool),
                bonded=np.zeros(m, bool),
            ),
            wall_contacts=WallContacts(
                grain=np.zeros(0, np.int32),
                wall=np.zeros(0, np.int8),
                point=np.zeros((0, 2)),
                normal=np.zeros((0, 2)),
                fn=np.zeros(0),
                ft=np.zeros(0),
            ),
            solver={"unbalanced_ratio": 0.0, "n_contacts": m},
        )
        w.write_frame(frame)
    w.complete(timings={"synthetic": True})
    return str(path), run_id
