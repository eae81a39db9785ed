"""Grain geometry in numpy: areas, lab-frame vertices, gaps of many pairs at once.

The lowest layer (numpy only): the engines' set-up (the random initial gas) and the analyses
(the sample's state: solid fraction, overlaps, long axes) use the same functions, so what the
preparation builds and what the state reports are measured alike.

Conventions (those of the store, ``docs/conventions.md``): a grain is a disk (``n_vertices``
0) of radius R, or a convex polygon given by body-frame vertices (counter-clockwise, centred on
the centroid, padded to V_max by repeating the last one) turned by its rotation θ
(counter-clockwise) and placed at its centroid. For a pair (i, j) the normal points from j to
i and the *gap* is the signed distance between the two surfaces (negative: interpenetration).

- disk–disk: g = |x_i − x_j| − R_i − R_j, exact.
- polygon–disk: signed distance of the centre to the polygon boundary minus R, exact.
- polygon–polygon: separating axes, g = max over the edges of both polygons of the least
  signed distance of the other's vertices to the edge. For convex polygons that overlap this
  is exactly minus the penetration depth (the least translation that separates them); for
  polygons apart it is a lower bound of their distance, exact when a vertex faces an edge.
"""

from __future__ import annotations

import numpy as np

__all__ = ["polygon_areas", "grain_areas", "lab_vertices", "pair_gaps", "long_axis_angles"]


def _edges(v: np.ndarray, nv: np.ndarray):
    """Outward unit normals (P, V, 2) of the edges k → k+1 of padded polygons, and a mask
    of the real edges (k < nv)."""
    V = v.shape[1]
    k = np.arange(V)
    nxt = np.where(k[None, :] + 1 < nv[:, None], k[None, :] + 1, 0)
    e = np.take_along_axis(v, nxt[..., None], axis=1) - v
    length = np.linalg.norm(e, axis=-1)
    valid = (k[None, :] < nv[:, None]) & (length > 0)
    n = np.stack([e[..., 1], -e[..., 0]], axis=-1) / np.where(length > 0, length, 1.0)[..., None]
    return n, valid, e


def polygon_areas(vertices: np.ndarray, n_vertices: np.ndarray) -> np.ndarray:
    """Areas (P,) of padded counter-clockwise polygons (shoelace formula)."""
    v = np.asarray(vertices, dtype=np.float64)
    nv = np.asarray(n_vertices)
    _, valid, e = _edges(v, nv)
    c = v[..., 0] * e[..., 1] - v[..., 1] * e[..., 0]  # p × (q − p) = p × q
    return 0.5 * np.where(valid, c, 0.0).sum(axis=1)


def grain_areas(radius, n_vertices=None, vertices=None) -> np.ndarray:
    """True areas (N,) of the grains: π R² for disks, the polygon's own area otherwise."""
    r = np.asarray(radius, dtype=np.float64)
    a = np.pi * r**2
    if n_vertices is None or vertices is None:
        return a
    nv = np.asarray(n_vertices)
    poly = nv > 0
    if poly.any():
        a = a.copy()
        a[poly] = polygon_areas(np.asarray(vertices)[poly], nv[poly])
    return a


def lab_vertices(vertices: np.ndarray, position: np.ndarray, rotation: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Body-frame vertices (N, V, 2) turned by ``rotation`` (N,) and placed at ``position``."""
    c, s = np.cos(rotation)[:, None], np.sin(rotation)[:, None]
    v = scale * np.asarray(vertices, dtype=np.float64)
    x = c * v[..., 0] - s * v[..., 1]
    y = s * v[..., 0] + c * v[..., 1]
    return np.stack([x, y], axis=-1) + np.asarray(position)[:, None, :]


def _sat(A, na, B, nb):
    """Largest separation of B from an edge of A, per pair: (P,)."""
    n, valid, _ = _edges(A, na)
    d = np.einsum("pkc,pmc->pkm", n, B) - np.einsum("pkc,pkc->pk", n, A)[..., None]
    mb = np.arange(B.shape[1])[None, :] < nb[:, None]
    d = np.where(mb[:, None, :], d, np.inf).min(axis=2)
    return np.where(valid, d, -np.inf).max(axis=1)


def _polygon_disk(P, nvp, c, r):
    """Signed distance of disks (c, r) to polygons P, per pair."""
    n, valid, e = _edges(P, nvp)
    s = np.einsum("pkc,pkc->pk", c[:, None, :] - P, n)
    s = np.where(valid, s, -np.inf).max(axis=1)
    t = np.einsum("pkc,pkc->pk", c[:, None, :] - P, e) / np.maximum(np.einsum("pkc,pkc->pk", e, e), 1e-300)
    q = P + np.clip(t, 0.0, 1.0)[..., None] * e
    dist = np.where(valid, np.linalg.norm(c[:, None, :] - q, axis=-1), np.inf).min(axis=1)
    return np.where(s > 0, dist, s) - r


def pair_gaps(pairs, position, rotation, radius, n_vertices=None, vertices=None, scale: float = 1.0) -> np.ndarray:
    """Signed gaps (M,) of grain pairs (M, 2) in a configuration (the module's definitions);
    ``scale`` multiplies every grain's size (radius and vertices) about its centroid."""
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    x = np.asarray(position, dtype=np.float64)
    r = scale * np.asarray(radius, dtype=np.float64)
    i, j = pairs[:, 0], pairs[:, 1]
    gap = np.linalg.norm(x[i] - x[j], axis=1) - r[i] - r[j]
    if n_vertices is None or vertices is None or len(pairs) == 0:
        return gap
    nv = np.asarray(n_vertices)
    pi, pj = nv[i] > 0, nv[j] > 0
    if not (pi | pj).any():
        return gap
    rot = np.zeros(len(x)) if rotation is None else np.asarray(rotation, dtype=np.float64)
    both = pi & pj
    if both.any():
        a, b = i[both], j[both]
        A = lab_vertices(vertices[a], x[a], rot[a], scale)
        B = lab_vertices(vertices[b], x[b], rot[b], scale)
        gap[both] = np.maximum(_sat(A, nv[a], B, nv[b]), _sat(B, nv[b], A, nv[a]))
    one = pi ^ pj
    if one.any():
        p = np.where(pi[one], i[one], j[one])
        d = np.where(pi[one], j[one], i[one])
        P = lab_vertices(vertices[p], x[p], rot[p], scale)
        gap[one] = _polygon_disk(P, nv[p], x[d], r[d])
    return gap


def long_axis_angles(vertices, n_vertices, rotation) -> np.ndarray:
    """Orientation (N,) in [0, π) of each polygon's long axis: the principal direction of its
    vertices' second moment (the direction of largest extent), turned by ``rotation``."""
    v = np.asarray(vertices, dtype=np.float64)
    nv = np.asarray(n_vertices)
    mask = (np.arange(v.shape[1])[None, :] < nv[:, None]).astype(float)
    c = (v * mask[..., None]).sum(axis=1) / np.maximum(nv, 1)[:, None]
    d = (v - c[:, None, :]) * mask[..., None]
    sxx = (d[..., 0] ** 2).sum(axis=1)
    syy = (d[..., 1] ** 2).sum(axis=1)
    sxy = (d[..., 0] * d[..., 1]).sum(axis=1)
    body = 0.5 * np.arctan2(2 * sxy, sxx - syy)
    return np.mod(body + np.asarray(rotation, dtype=np.float64), np.pi)
