"""Polygon grains: mass properties against closed forms, the generation law, and the
separating-axis narrow phase against a brute-force reference on random pairs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import mixed, parked, system

from gkin.engines.shared import grains as G


def regular(n, r, phase=0.0):
    t = phase + 2 * np.pi * np.arange(n) / n
    return r * np.column_stack([np.cos(t), np.sin(t)])


@pytest.mark.parametrize("n", [3, 4, 5, 6, 8, 12])
def test_regular_polygon_properties(n):
    r = 1.3e-3
    shift = np.array([0.2, -0.7])
    area, c, j = G.polygon_properties(regular(n, r, 0.3) + shift)
    a_exact = 0.5 * n * r**2 * math.sin(2 * math.pi / n)
    assert area == pytest.approx(a_exact, rel=1e-12)
    np.testing.assert_allclose(c, shift, atol=1e-15)
    # polar second moment of a regular n-gon of circumradius r: (A r²/6)(1 + 2 cos²(π/n))
    assert j == pytest.approx(a_exact * r**2 / 6 * (1 + 2 * math.cos(math.pi / n) ** 2), rel=1e-12)


def test_rectangle_properties_and_grains():
    w, h, rho, t = 3e-3, 1e-3, 2650.0, 0.5
    v = np.array([[0, 0], [w, 0], [w, h], [0, h]]) + [1.0, 2.0]
    area, c, j = G.polygon_properties(v)
    assert area == pytest.approx(w * h, rel=1e-12)
    np.testing.assert_allclose(c, [1.0 + w / 2, 2.0 + h / 2], rtol=1e-14)
    assert j == pytest.approx(w * h * (w**2 + h**2) / 12, rel=1e-9)
    g = G.polygons([v], rho, t)
    m = rho * t * w * h
    assert g.mass[0] == pytest.approx(m, rel=1e-12)
    assert g.inertia[0] == pytest.approx(m * (w**2 + h**2) / 12, rel=1e-9)
    assert g.radius[0] == pytest.approx(0.5 * math.hypot(w, h), rel=1e-12)
    np.testing.assert_allclose(g.vertices[0].mean(axis=0), 0.0, atol=1e-15)  # centred on the centroid
    with pytest.raises(ValueError):
        G.polygons([v[::-1]], rho)  # clockwise


@pytest.mark.parametrize("elongation", [1.0, 3.0])
def test_random_polygons_follow_the_law(elongation):
    rng = np.random.default_rng(7)
    d = rng.uniform(1e-3, 3e-3, 400)
    verts = G.random_polygon_vertices(d, rng, elongation=elongation, n_min=5, n_max=8, jitter=0.3)
    counts = np.array([len(v) for v in verts])
    assert counts.min() == 5 and counts.max() == 8
    ratios, axes = [], []
    for v, di in zip(verts, d):
        e = np.roll(v, -1, axis=0) - v
        turn = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
        assert np.all(turn > 0)  # convex, counter-clockwise
        assert np.sqrt((v**2).sum(axis=1)).max() <= 0.5 * di * (1 + 1e-12)  # inscribed in d
        # aspect ratio: extents along the principal axes of the vertices
        u, s, vt = np.linalg.svd(v - v.mean(axis=0))
        p = (v - v.mean(axis=0)) @ vt.T
        ext = np.ptp(p, axis=0)
        ratios.append(ext.max() / ext.min())
        axes.append(np.arctan2(vt[0, 1], vt[0, 0]) % np.pi)
    med = np.median(ratios)
    if elongation == 1.0:
        assert med < 1.35
    else:
        assert 2.5 < med < 3.3
    # no preferential direction: the long axes' orientation tensor is isotropic, |⟨e^{2iθ}⟩| of
    # 400 random directions ~ 1/√400 = 0.05 (a fixed direction would give 1), and every
    # quarter of [0, π) holds its share
    axes = np.asarray(axes)
    assert abs(np.mean(np.exp(2j * axes))) < 0.15
    quarters = np.histogram(axes, bins=4, range=(0.0, np.pi))[0]
    assert quarters.min() > 0.6 * len(axes) / 4
    g = G.polygons(verts, 2650.0)
    assert np.all(g.mass > 0) and np.all(g.inertia > 0)


# ---------------------------------------------------------------------------- separating axes
def _inside(p, poly):
    e = np.roll(poly, -1, axis=0) - poly
    return np.all(e[:, 0] * (p[1] - poly[:, 1]) - e[:, 1] * (p[0] - poly[:, 0]) >= 0)


def _seg_dist(p, a, b):
    e = b - a
    t = np.clip((p - a) @ e / (e @ e), 0, 1)
    return np.linalg.norm(p - (a + t * e)), 0 < t < 1


def brute_force(A, B, n_dir=20000):
    """Overlap, penetration depth and its direction by scanning directions; distance and
    whether the closest features are a vertex and an edge interior otherwise."""

    def segs(P):
        return list(zip(P, np.roll(P, -1, axis=0)))

    cross = any(_segments_intersect(a, b, c, d) for a, b in segs(A) for c, d in segs(B))
    overlap = cross or _inside(A[0], B) or _inside(B[0], A)
    if overlap:
        t = np.linspace(0, 2 * np.pi, n_dir, endpoint=False)
        u = np.column_stack([np.cos(t), np.sin(t)])
        pa, pb = A @ u.T, B @ u.T
        # moving B along u by s separates them when s ≥ max(pa) − min(pb)
        depth = pa.max(axis=0) - pb.min(axis=0)
        k = depth.argmin()
        # the extent has a kink at the minimum (first-order error of a coarse scan): refine
        t = t[k] + np.linspace(-2, 2, 4001) * (2 * np.pi / n_dir)
        u = np.column_stack([np.cos(t), np.sin(t)])
        depth = (A @ u.T).max(axis=0) - (B @ u.T).min(axis=0)
        k = depth.argmin()
        return True, depth[k], u[k]
    best, interior = np.inf, False
    for P, Q in ((A, B), (B, A)):
        for p in P:
            for a, b in segs(Q):
                d, inn = _seg_dist(p, a, b)
                if d < best:
                    best, interior = d, inn
    return False, best, interior


def _segments_intersect(a, b, c, d):
    def orient(p, q, r):
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    return (orient(a, b, c) * orient(a, b, d) < 0) and (orient(c, d, a) * orient(c, d, b) < 0)


def test_separating_axes_against_brute_force():
    rng = np.random.default_rng(11)
    R = 1e-3
    shapes = G.random_polygon_vertices([2 * R, 2 * R], rng, elongation=1.0)
    shapes[1] = G.random_polygon_vertices([2 * R], rng, elongation=3.0)[0]
    g = mixed(shapes)
    sys = system(g)
    n_over = n_sep = n_exact = 0
    try:
        for _ in range(150):
            x = parked(2)
            x[0] = (0.0, 0.01)
            x[1] = x[0] + rng.uniform(-1.6, 1.6, 2) * 2 * R * 0.8
            rot = np.zeros(10)
            rot[:2] = rng.uniform(0, 2 * np.pi, 2)
            sys.set_state(x, rotation=rot)
            geo = sys.pair_geometry(1, 0)  # normal from 0 to 1
            lab = []
            for i in (0, 1):
                c, s = math.cos(rot[i]), math.sin(rot[i])
                v = g.vertices[i, : g.n_vertices[i]]
                lab.append(v @ np.array([[c, s], [-s, c]]) + x[i])
            A, B = lab[0], lab[1]
            over, val, extra = brute_force(A, B)
            if geo["points"] == 0:
                assert not over
                continue
            g_sat = geo["gap"].min()
            if over:
                n_over += 1
                assert g_sat < 0
                assert -g_sat == pytest.approx(val, rel=2e-3, abs=1e-9)
                assert geo["normal"] @ extra > 0.999  # B (grain 1) pushed out along the normal
                for p, gp in zip(geo["point"], geo["gap"]):  # points in the overlap, to ±|g|/2
                    for P in (A, B):
                        dist = (
                            0.0
                            if _inside(p, P)
                            else min(_seg_dist(p, a, b)[0] for a, b in zip(P, np.roll(P, -1, axis=0)))
                        )
                        assert dist <= 0.5 * abs(gp) + 1e-12
            else:
                n_sep += 1
                assert g_sat > 0
                if extra:  # a vertex facing an edge: the gap is the distance
                    n_exact += 1
                    assert g_sat == pytest.approx(val, rel=1e-9)
    finally:
        sys.release()
    assert n_over >= 30 and n_sep >= 30 and n_exact >= 10


# --------------------------------------------------------------------------- degenerate pairs
SIDE = 2e-3  # squares of side 2 mm (R = 1e-3 in test_cd)
ALERT_CD = 2e-5  # the alert distance of test_cd.system


def _squares(x1, rot1=0.0):
    """Grain 0: a square at the origin-ish; grain 1 at x1 turned by rot1."""
    h = SIDE / 2
    sq = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
    g = mixed([sq, sq])
    x = parked(2)
    x[0] = (0.0, 0.01)
    x[1] = x[0] + np.asarray(x1)
    rot = np.zeros(10)
    rot[1] = rot1
    return g, x, rot


def _pair_geometry(g, x, rot):
    """The narrow phase of grains 1 and 0 (normal from 0 to 1) in this configuration."""
    sys = system(g)
    try:
        sys.set_state(x, rotation=rot)
        return sys.pair_geometry(1, 0)
    finally:
        sys.release()


def test_corner_to_corner_within_alert_is_a_contact():
    """Two squares turned by 45°, corner facing corner 0.5 × alert apart: the clipping of the
    incident edge is empty, so the closest features give the contact (before: no point at all,
    found only once the corners had interpenetrated)."""
    d = SIDE / math.sqrt(2)  # half-diagonal
    gap = 0.5 * ALERT_CD
    g, x, rot = _squares((0.0, 2 * d + gap))
    rot[0] = rot[1] = math.pi / 4
    geo = _pair_geometry(g, x, rot)
    assert geo["points"] == 1
    assert geo["gap"][0] == pytest.approx(gap, rel=1e-9)
    np.testing.assert_allclose(geo["normal"], [0.0, 1.0], atol=1e-9)  # from grain 0 to grain 1
    np.testing.assert_allclose(geo["point"][0], x[0] + (0.0, d + gap / 2), atol=1e-12)


def test_vertex_at_an_edge_end_gives_one_point():
    """Square 1 resting on square 0 shifted by a full side: the two touch only where a corner
    of each meets the end of the other's edge. Clipping gives a segment of zero length, whose
    two ends are one point: it is one contact point (before: two identical points, a contact
    counted twice)."""
    gap = 1e-7
    g, x, rot = _squares((SIDE, SIDE + gap))
    geo = _pair_geometry(g, x, rot)
    assert geo["points"] == 1
    assert geo["gap"][0] == pytest.approx(gap, rel=1e-6)


def test_reference_edge_and_point_slots_are_stable_under_tiny_rotations():
    """Square 1 flat on square 0 (face to face, slightly overlapping), turned by ±1e-7 rad: the
    same two contact points in the same slots (the warm start is per slot), not swapped because
    the reference edge moved from one square to the other (before: the slots swapped)."""
    pts = []
    for eps in (1e-7, -1e-7):
        g, x, rot = _squares((0.3 * SIDE, SIDE - 1e-6), rot1=eps)
        geo = _pair_geometry(g, x, rot)
        assert geo["points"] == 2
        pts.append(geo["point"])
    np.testing.assert_allclose(pts[0], pts[1], atol=1e-9)


def test_numpy_pair_gaps_against_brute_force():
    """gkin.core.geometry.pair_gaps (what the preparation and the sample's state use): exact
    penetration depth of overlapping polygons, exact distance when a vertex faces an edge, and a
    lower bound otherwise; polygon–disk and disk–disk exact."""
    from gkin.core import geometry

    rng = np.random.default_rng(3)
    R = 1e-3
    verts = G.random_polygon_vertices([2 * R] * 60, rng, elongation=1.0)
    verts += G.random_polygon_vertices([2 * R] * 60, rng, elongation=3.0)
    g = G.polygons(verts, 2650.0)
    n = g.n
    x = rng.uniform(0, 3.2 * R, (n, 2))
    rot = rng.uniform(0, 2 * np.pi, n)
    pairs = np.column_stack([np.arange(0, n, 2), np.arange(1, n, 2)])
    gaps = geometry.pair_gaps(pairs, x, rot, g.radius, g.n_vertices, g.vertices)
    lab = geometry.lab_vertices(g.vertices, x, rot)
    n_over = n_exact = 0
    for (i, j), gp in zip(pairs, gaps):
        A, B = lab[i, : g.n_vertices[i]], lab[j, : g.n_vertices[j]]
        over, val, extra = brute_force(A, B)
        if over:
            n_over += 1
            assert gp == pytest.approx(-val, rel=1e-4)
        else:
            assert 0 < gp <= val * (1 + 1e-9)
            if extra:
                n_exact += 1
                assert gp == pytest.approx(val, rel=1e-9)
    assert n_over >= 5 and n_exact >= 5
    # a disk against a polygon: the exact distance (here against the polygon's own vertices)
    nv = g.n_vertices.copy()
    nv[1] = 0  # grain 1 a disk of radius R/2
    r = g.radius.copy()
    r[1] = 0.5 * R
    x[1] = x[0] + (3 * R, 0.0)
    gp = geometry.pair_gaps([[0, 1]], x, rot, r, nv, g.vertices)[0]
    A = lab[0, : g.n_vertices[0]]
    d = min(_seg_dist(x[1], a, b)[0] for a, b in zip(A, np.roll(A, -1, axis=0)))
    assert gp == pytest.approx(d - 0.5 * R, rel=1e-12)
