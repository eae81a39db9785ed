"""Neighbour definitions: which pairs (n, m) of grains carry a local kinematic variable.

- ``contact``: the stored contacts of frame a.
- ``distance(a)``: eq. 8, d_nm ≤ (R_n + R_m)(1 + a).
- ``radius(c)``: d_nm ≤ c·D_mean — the paper's "r ≤ 2.3 D_m" (D_mean the mean diameter).
- ``delaunay``: the edges of the Delaunay triangulation of the centres (the "local array" of
  Section 3.2) no longer than ``MAX_EDGE_FACTOR`` = 2 times the sum of their grains' radii: the
  convex hull's long boundary edges (tens of diameters across a concave boundary) are not
  neighbours (the same criterion as the local arrays of :mod:`gkin.analysis.estimators`).

All use a KD-tree (scipy.spatial.cKDTree) or the triangulation: O(N log N). Pairs are returned
as an (M, 2) int64 array with n < m, sorted, each pair once.
"""

from __future__ import annotations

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
    return np.unique(p, axis=0)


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


def radius_pairs(positions, radii, c: float) -> np.ndarray:
    """Pairs with |x_n − x_m| ≤ c · D_mean (D_mean = mean diameter = 2 mean(R))."""
    x = np.asarray(positions, dtype=float)
    cutoff = c * 2.0 * float(np.mean(radii))
    return canonical_pairs(cKDTree(x).query_pairs(cutoff, output_type="ndarray"))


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


@hookimpl
def gkin_neighbour_definitions():
    return [
        NeighbourDefinition("contact", lambda inc: canonical_pairs(inc.contact_pairs()), contacts=True,
                            doc="the stored contacts of frame a"),
        *[NeighbourDefinition("distance", lambda inc, a: distance_pairs(inc.position, inc.radius, a),
                              params={"a": a}, doc="eq. 8: d ≤ (R_n + R_m)(1 + a)")
          for a in (0.1, 0.2)],
        *[NeighbourDefinition("radius", lambda inc, c: radius_pairs(inc.position, inc.radius, c),
                              params={"c": c}, doc="d ≤ c · D_mean")
          for c in (1.2, 1.5, 2.0, 2.3, 2.6, 3.0)],
        NeighbourDefinition("delaunay", lambda inc: delaunay_pairs(inc.position, inc.radius), version="2",
                            doc="Delaunay edges of the centres no longer than 2 (R_n + R_m)"),
    ]
