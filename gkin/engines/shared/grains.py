"""Grain generation: size distribution, disks, mass and inertia, initial placement.

Disks of radius R and thickness t (PFC2D's unit thickness by default):
m = ρ π R² t,  I = m R² / 2.
Diameters are drawn from a uniform distribution on [d_min, d_max] with a seeded generator.

Placement: a random gas (:func:`random_gas`). Grains are placed one batch at a time at
uniform random positions in a box [0, W] × [0, H], largest first, each kept only if it overlaps
no grain already placed (random sequential addition, with the true shapes: disks by distance,
polygons by separating axes, :mod:`gkin.core.geometry`). The box is sized from the grains' *true*
areas, W·H = Σ A / φ₀, so every shape starts from the same solid fraction φ₀; polygons keep the
random orientation they were generated with (no preferential direction, elongated ones
included). There is no lattice, hence no imprint of one on the fabric.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from gkin.core import geometry
from gkin.errors import InputError

DISK, POLYGON = 0, 1  # stored ``shape`` codes
SHAPES = ("disk", "polygon", "elongated")


@dataclass(frozen=True)
class Grains:
    radius: np.ndarray  # (N,) m; circumscribed radius about the centroid for polygons
    mass: np.ndarray  # (N,) kg
    inertia: np.ndarray  # (N,) kg m²
    shape: np.ndarray | None = None  # (N,) DISK or POLYGON (None: all disks)
    vertices: np.ndarray | None = None  # (N, V_max, 2) body frame, counter-clockwise
    n_vertices: np.ndarray | None = None  # (N,)

    @property
    def n(self) -> int:
        return len(self.radius)

    @property
    def polygonal(self) -> bool:
        return self.shape is not None and bool(np.any(self.shape == POLYGON))

    def arrays(self) -> dict:
        """What the store keeps under ``grains/``."""
        out = {
            "radius": self.radius,
            "mass": self.mass,
            "inertia": self.inertia,
            "shape": np.zeros(self.n, np.int8) if self.shape is None else self.shape.astype(np.int8),
        }
        if self.polygonal:
            out["vertices"] = self.vertices
            out["n_vertices"] = self.n_vertices.astype(np.int32)
        return out

    def take(self, order) -> Grains:
        """The grains in the order ``order`` (an index array): grain k is grain ``order[k]``."""

        def t(a):
            return None if a is None else np.asarray(a)[order]

        return Grains(
            radius=t(self.radius),
            mass=t(self.mass),
            inertia=t(self.inertia),
            shape=t(self.shape),
            vertices=t(self.vertices),
            n_vertices=t(self.n_vertices),
        )

    @classmethod
    def from_arrays(cls, a: dict) -> Grains:
        """The inverse of :meth:`arrays` (a stored run's grains)."""

        def get(k):
            return None if k not in a else np.asarray(a[k])

        return cls(
            radius=get("radius"),
            mass=get("mass"),
            inertia=get("inertia"),
            shape=get("shape"),
            vertices=get("vertices"),
            n_vertices=get("n_vertices"),
        )


def disks(radius, density: float, thickness: float = 1.0) -> Grains:
    r = np.asarray(radius, dtype=np.float64)
    m = density * math.pi * r**2 * thickness
    return Grains(radius=r, mass=m, inertia=0.5 * m * r**2)


def polygon_properties(vertices) -> tuple[float, np.ndarray, float]:
    """Area, centroid and polar second moment of area about the centroid of a simple polygon
    given counter-clockwise (vertices (n, 2)); mass = ρ t A, inertia = ρ t J."""
    p0 = np.asarray(vertices, dtype=np.float64)
    o = p0.mean(axis=0)  # work relative to the vertices' mean: no cancellation far from the origin
    p = p0 - o
    q = np.roll(p, -1, axis=0)
    c = p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]
    area = 0.5 * c.sum()
    centroid = ((p + q) * c[:, None]).sum(axis=0) / (6.0 * area)
    j0 = (
        c * (p[:, 0] ** 2 + p[:, 0] * q[:, 0] + q[:, 0] ** 2 + p[:, 1] ** 2 + p[:, 1] * q[:, 1] + q[:, 1] ** 2)
    ).sum() / 12.0
    return float(area), centroid + o, float(j0 - area * centroid.dot(centroid))


def polygons(vertex_lists, density: float, thickness: float = 1.0) -> Grains:
    """Rigid convex polygons from their vertices (each (n_k, 2), counter-clockwise, any frame):
    recentred on their centroids."""
    n = len(vertex_lists)
    v_max = max(len(v) for v in vertex_lists)
    verts = np.zeros((n, v_max, 2))
    nv = np.zeros(n, np.int32)
    mass, inertia, radius = np.zeros(n), np.zeros(n), np.zeros(n)
    for i, v in enumerate(vertex_lists):  # set-up only, once per run
        v = np.asarray(v, dtype=np.float64)
        area, c, j = polygon_properties(v)
        if area <= 0:
            raise ValueError(f"polygon {i}: vertices must be counter-clockwise with a positive area")
        b = v - c
        verts[i, : len(v)] = b
        verts[i, len(v) :] = b[-1]  # padding repeats the last vertex (never read by the engine)
        nv[i] = len(v)
        mass[i] = density * thickness * area
        inertia[i] = density * thickness * j
        radius[i] = np.sqrt((b**2).sum(axis=1)).max()
    return Grains(
        radius=radius, mass=mass, inertia=inertia, shape=np.full(n, POLYGON, np.int8), vertices=verts, n_vertices=nv
    )


def random_polygon_vertices(
    diameters, rng: np.random.Generator, *, elongation: float = 1.0, n_min: int = 5, n_max: int = 8, jitter: float = 0.3
) -> list[np.ndarray]:
    """Vertices of random convex polygons inscribed in each diameter (the law in the module
    docstring); ``elongation`` 1 gives polygons without preferential direction."""
    d = np.asarray(diameters, dtype=np.float64)
    n = len(d)
    counts = rng.integers(n_min, n_max + 1, size=n)
    phi0 = rng.uniform(0.0, 2 * np.pi, size=n)
    # long axes: a stratified random sample of [0, π) (each uniform, the sample exactly isotropic
    # up to 1/n: no preferential direction from the draw itself)
    psi = np.pi * (rng.permutation(n) + rng.uniform(0.0, 1.0, size=n)) / n
    xi = rng.uniform(-jitter, jitter, size=(n, n_max))
    k = np.arange(n_max)
    phi = phi0[:, None] + 2 * np.pi / counts[:, None] * (k[None, :] + xi)
    a = 0.5 * d[:, None]
    x, y = a * np.cos(phi), a / elongation * np.sin(phi)
    if elongation != 1.0:
        c, s = np.cos(psi)[:, None], np.sin(psi)[:, None]
        x, y = c * x - s * y, s * x + c * y
    v = np.stack([x, y], axis=-1)
    return [v[i, : counts[i]] for i in range(n)]


def make_grains(
    shape: str,
    diameters,
    density: float,
    thickness: float,
    rng: np.random.Generator,
    *,
    elongation: float = 3.0,
    n_min: int = 5,
    n_max: int = 8,
    jitter: float = 0.3,
) -> Grains:
    """Grains of one of :data:`SHAPES` with the given diameters."""
    if shape == "disk":
        return disks(0.5 * np.asarray(diameters), density, thickness)
    lam = elongation if shape == "elongated" else 1.0
    return polygons(
        random_polygon_vertices(diameters, rng, elongation=lam, n_min=n_min, n_max=n_max, jitter=jitter),
        density,
        thickness,
    )


def uniform_diameters(n: int, d_min: float, d_max: float, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(d_min, d_max, size=n)


def areas(g: Grains) -> np.ndarray:
    """True areas (N,) of the grains, m² (per unit thickness)."""
    return geometry.grain_areas(g.radius, g.n_vertices if g.polygonal else None, g.vertices if g.polygonal else None)


def gas_box(total_area: float, fraction: float, aspect_ratio: float, width: float | None = None) -> tuple[float, float]:
    """(W, H) of the box in which grains of total true area ``total_area`` have solid fraction
    ``fraction``: H/W = ``aspect_ratio``; a given ``width`` fixes W instead (then H = W·aspect)."""
    if width is not None:
        return float(width), float(width * aspect_ratio)
    w = np.sqrt(total_area / (fraction * aspect_ratio))
    return float(w), float(w * aspect_ratio)


class GasError(InputError):
    """The grains do not fit the box as a random gas (the solid fraction is too high)."""


def random_gas(
    g: Grains,
    box: tuple[float, float],
    rng: np.random.Generator,
    *,
    scale: float = 1.0,
    clearance: float = 0.0,
    max_rounds: int = 400,
) -> np.ndarray:
    """Centroids (N, 2) of a random gas of the grains ``g`` (sizes × ``scale``) in the box
    [0, W] × [0, H] (the module docstring); no two grains closer than ``clearance`` and none
    nearer a wall than that. Raises :class:`GasError` when it cannot place every grain."""
    W, H = box
    n = g.n
    R = scale * np.asarray(g.radius, dtype=np.float64)  # circumscribed radii
    nv = g.n_vertices if g.polygonal else None
    verts = g.vertices if g.polygonal else None
    rot = np.zeros(n)
    pos = np.full((n, 2), np.nan)
    placed = np.zeros(n, bool)
    todo = np.argsort(-R, kind="stable")
    lo = R + clearance
    if np.any(2 * lo >= min(W, H)):
        raise GasError(f"a grain of diameter {2 * R.max():g} m does not fit a {W:g} m × {H:g} m box")
    reach = 2 * R.max() + clearance
    for _ in range(max_rounds):
        if todo.size == 0:
            return pos
        # several proposals per grain when few are left (the free space is then small)
        tries = int(np.clip(4096 // todo.size, 1, 256))
        who = np.repeat(todo, tries)
        p = np.column_stack([rng.uniform(lo[who], W - lo[who]), rng.uniform(lo[who], H - lo[who])])
        bad = np.zeros(who.size, bool)
        if placed.any():  # against the grains already there
            done = np.flatnonzero(placed)
            m = cKDTree(pos[done]).sparse_distance_matrix(cKDTree(p), reach, output_type="ndarray")
            if len(m):
                tmp = np.vstack([pos, p])  # proposal q is grain n + q here
                pairs = np.column_stack([n + m["j"], done[m["i"]]])
                gaps = geometry.pair_gaps(
                    pairs,
                    tmp,
                    np.zeros(len(tmp)),
                    np.r_[R, R[who]] / scale,
                    None if nv is None else np.r_[nv, nv[who]],
                    None if verts is None else np.vstack([verts, verts[who]]),
                    scale,
                )
                bad[np.unique(m["j"][gaps < clearance])] = True
        # the first good proposal of each grain
        first = np.flatnonzero(~bad)
        _, k = np.unique(who[first], return_index=True)
        first = first[k]
        cand, p = who[first], p[first]
        pos[cand] = p
        keep = np.ones(cand.size, bool)
        m = cKDTree(p).query_pairs(reach, output_type="ndarray")  # within the batch: the later one goes
        if len(m):
            gaps = geometry.pair_gaps(cand[m], pos, rot, R / scale, nv, verts, scale)
            keep[np.unique(m[gaps < clearance].max(axis=1))] = False
        placed[cand[keep]] = True
        pos[cand[~keep]] = np.nan
        todo = todo[~placed[todo]]
    raise GasError(
        f"{todo.size} of {n} grains could not be placed in a {W:g} m × {H:g} m box as a "
        "random gas: lower the initial solid fraction"
    )
