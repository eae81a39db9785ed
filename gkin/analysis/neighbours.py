"""Neighbour definitions: which pairs (n, m) of grains carry a local kinematic variable.

- ``contact``: the stored contacts of frame a.
- ``distance(a)``: eq. 8, d_nm ≤ (R_n + R_m)(1 + a).
- ``radius(c)``: d_nm ≤ c·D_mean — the paper's "r ≤ 2.3 D_m" (D_mean the mean diameter), for
  c in ``RADII`` (1.2 to 6): the cumulative view, every pair closer than c.
- ``shell(lo,hi)``: lo·D_mean < d_nm ≤ hi·D_mean, between consecutive ``RADII``: the pairs at a
  distance, which a cumulative r ≤ c mixes with all the nearer ones (where the field stops
  being affine with distance).
- ``delaunay``: the edges of the Delaunay triangulation of the centres (the "local array" of
  Section 3.2) no longer than ``MAX_EDGE_FACTOR`` = 2 times the sum of their grains' radii: the
  convex hull's long boundary edges (tens of diameters across a concave boundary) are not
  neighbours (the same criterion as the local arrays of :mod:`gkin.analysis.estimators`).

All use a KD-tree (scipy.spatial.cKDTree) or the triangulation: O(N log N); the registered
radius and shell definitions share one query per increment, at the largest radius (the pairs
and their distances, filtered for each). Pairs are returned as an (M, 2) int64 array with n < m,
sorted, each pair once.
"""

from __future__ import annotations

import threading

import numpy as np
from scipy.spatial import Delaunay, cKDTree

from gkin.analysis.estimators import MAX_EDGE_FACTOR
from gkin.analysis.items import NeighbourDefinition
from gkin.analysis.plugins import hookimpl


def canonical_pairs(pairs: np.ndarray) -> np.ndarray:
    """(M, 2) int64 pairs with n < m, sorted, each once (either orientation given)."""
    p = np.sort(np.asarray(pairs, dtype=np.int64).reshape(-1, 2), axis=1)
    if len(p) == 0:
        return p
    base = int(p[:, 1].max()) + 1  # one integer per pair, in the rows' lexicographic order
    key = np.unique(p[:, 0] * base + p[:, 1])
    return np.column_stack([key // base, key % base])


def distance_pairs(positions, radii, a: float) -> np.ndarray:
    """Eq. 8: pairs with |x_n − x_m| ≤ (R_n + R_m)(1 + a)."""
    x = np.asarray(positions, dtype=float)
    r = np.asarray(radii, dtype=float)
    cand = cKDTree(x).query_pairs(2 * r.max() * (1 + a), output_type="ndarray")
    if len(cand) == 0:
        return np.zeros((0, 2), np.int64)
    d = np.linalg.norm(x[cand[:, 0]] - x[cand[:, 1]], axis=1)
    keep = d <= (r[cand[:, 0]] + r[cand[:, 1]]) * (1 + a)
    return canonical_pairs(cand[keep])


RADII = (1.2, 1.5, 2.0, 2.3, 2.6, 3.0, 4.0, 5.0, 6.0)  # c = r / D_mean of radius(c); shells between


def pairs_within(positions, cutoff: float) -> tuple[np.ndarray, np.ndarray]:
    """(canonical pairs (M, 2), their centre distances (M,)) of the pairs with |x_n − x_m| ≤
    ``cutoff``; the distances computed here, so that any cutoff's pairs are those of a larger
    one's filtered by ``d ≤ cutoff``."""
    x = np.asarray(positions, dtype=float)
    p = canonical_pairs(cKDTree(x).query_pairs(cutoff * (1 + 1e-9), output_type="ndarray"))
    d = np.linalg.norm(x[p[:, 1]] - x[p[:, 0]], axis=1) if len(p) else np.zeros(0)
    keep = d <= cutoff
    return p[keep], d[keep]


def radius_pairs(positions, radii, c: float) -> np.ndarray:
    """Pairs with |x_n − x_m| ≤ c · D_mean (D_mean = mean diameter = 2 mean(R))."""
    return pairs_within(positions, c * 2.0 * float(np.mean(radii)))[0]


def shell_pairs(positions, radii, lo: float, hi: float) -> np.ndarray:
    """Pairs with lo · D_mean < |x_n − x_m| ≤ hi · D_mean."""
    d_mean = 2.0 * float(np.mean(radii))
    p, d = pairs_within(positions, hi * d_mean)
    return p[d > lo * d_mean]


_near_cache = threading.local()  # per thread: (increment, pairs, distances, D_mean) of the last one


def _near(inc) -> tuple[np.ndarray, np.ndarray, float]:
    """The pairs of ``inc`` within the largest registered radius and their distances, computed
    once per increment (per thread)."""
    got = getattr(_near_cache, "last", None)
    if got is None or got[0] is not inc:
        d_mean = 2.0 * float(np.mean(inc.radius))
        p, d = pairs_within(inc.position, RADII[-1] * d_mean)
        got = _near_cache.last = (inc, p, d, d_mean)
    return got[1], got[2], got[3]


def _radius(inc, c: float) -> np.ndarray:
    p, d, d_mean = _near(inc)
    return p[d <= c * d_mean] if c <= RADII[-1] else radius_pairs(inc.position, inc.radius, c)


def _shell(inc, lo: float, hi: float) -> np.ndarray:
    p, d, d_mean = _near(inc)
    if hi > RADII[-1]:
        return shell_pairs(inc.position, inc.radius, lo, hi)
    return p[(d > lo * d_mean) & (d <= hi * d_mean)]


def delaunay_pairs(positions, radii=None) -> np.ndarray:
    """Edges of the Delaunay triangulation of the centres; with radii, those of length at most
    MAX_EDGE_FACTOR (R_n + R_m)."""
    x = np.asarray(positions, dtype=float)
    s = Delaunay(x).simplices
    edges = canonical_pairs(np.concatenate([s[:, [0, 1]], s[:, [1, 2]], s[:, [2, 0]]]))
    if radii is None:
        return edges
    r = np.asarray(radii, dtype=float)
    d = np.linalg.norm(x[edges[:, 1]] - x[edges[:, 0]], axis=1)
    return edges[d <= MAX_EDGE_FACTOR * (r[edges[:, 0]] + r[edges[:, 1]])]


# ------------------------------------------------------------------ brute force (the references)
# Each rule stated over every pair, O(N²), with no tree and no triangulation: what the kit
# (gkin.testing.check_neighbour_definition) compares the definitions with, pair for pair.
def _every_pair(positions) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x = np.asarray(positions, dtype=float)
    i, j = np.triu_indices(len(x), 1)
    return i, j, np.linalg.norm(x[j] - x[i], axis=1)


def brute_distance(positions, radii, a: float) -> np.ndarray:
    i, j, d = _every_pair(positions)
    r = np.asarray(radii, dtype=float)
    keep = d <= (r[i] + r[j]) * (1 + a)
    return np.column_stack([i[keep], j[keep]])


def brute_shell(positions, radii, lo: float, hi: float) -> np.ndarray:
    i, j, d = _every_pair(positions)
    d_mean = 2.0 * float(np.mean(radii))
    keep = (d > lo * d_mean) & (d <= hi * d_mean)
    return np.column_stack([i[keep], j[keep]])


def brute_radius(positions, radii, c: float) -> np.ndarray:
    return brute_shell(positions, radii, -1.0, c)


def brute_delaunay(positions, radii) -> np.ndarray:
    """The Delaunay triangulation as the lower convex hull of the centres lifted onto the
    paraboloid z = x² + y² (another construction than scipy's Delaunay), its edges no longer
    than MAX_EDGE_FACTOR (R_n + R_m)."""
    from scipy.spatial import ConvexHull

    x = np.asarray(positions, dtype=float)
    c = x - x.mean(axis=0)
    hull = ConvexHull(np.column_stack([c, (c * c).sum(axis=1)]))
    lower = hull.simplices[hull.equations[:, 2] < 0]
    e = canonical_pairs(np.concatenate([lower[:, [0, 1]], lower[:, [1, 2]], lower[:, [2, 0]]]))
    r = np.asarray(radii, dtype=float)
    d = np.linalg.norm(x[e[:, 1]] - x[e[:, 0]], axis=1)
    return e[d <= MAX_EDGE_FACTOR * (r[e[:, 0]] + r[e[:, 1]])]


@hookimpl
def gkin_neighbour_definitions():
    return [
        NeighbourDefinition(
            "contact",
            lambda inc: canonical_pairs(inc.contact_pairs()),
            contacts=True,
            doc="the stored contacts of frame a",
        ),
        *[
            NeighbourDefinition(
                "distance",
                lambda inc, a: distance_pairs(inc.position, inc.radius, a),
                params={"a": a},
                doc="eq. 8: d ≤ (R_n + R_m)(1 + a)",
                reference=brute_distance,
            )
            for a in (0.1, 0.2)
        ],
        *[
            NeighbourDefinition("radius", _radius, params={"c": c}, doc="d ≤ c · D_mean", reference=brute_radius)
            for c in RADII
        ],
        *[
            NeighbourDefinition(
                "shell",
                _shell,
                params={"lo": lo, "hi": hi},
                doc="lo · D_mean < d ≤ hi · D_mean",
                reference=brute_shell,
            )
            for lo, hi in zip(RADII[:-1], RADII[1:])
        ],
        NeighbourDefinition(
            "delaunay",
            lambda inc: delaunay_pairs(inc.position, inc.radius),
            version="2",
            doc="Delaunay edges of the centres no longer than 2 (R_n + R_m)",
            reference=brute_delaunay,
        ),
    ]
