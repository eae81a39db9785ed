"""Grain generation: size distribution, disks, mass and inertia, initial placement.

Disks of radius R and thickness t (PFC2D's unit thickness by default):
m = ρ π R² t,  I = m R² / 2.
Diameters are drawn from a uniform distribution on [d_min, d_max] with a seeded generator.

Placement: a jittered lattice. Grains sit on a rectangular lattice of spacing
a = d_max (1 + gap), each displaced by a uniform random jitter of at most (a − d_max)/2 in
each direction and assigned a random diameter, so no two grains overlap and the walls
compact a disordered, non-overlapping gas (the "wall compaction" method of PFC users).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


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
        out = {"radius": self.radius, "mass": self.mass, "inertia": self.inertia,
               "shape": np.zeros(self.n, np.int8) if self.shape is None else self.shape.astype(np.int8)}
        if self.polygonal:
            out["vertices"] = self.vertices
            out["n_vertices"] = self.n_vertices.astype(np.int32)
        return out

    @classmethod
    def from_arrays(cls, a: dict) -> "Grains":
        """The inverse of :meth:`arrays` (a stored run's grains)."""
        get = (lambda k: None if k not in a else np.asarray(a[k]))
        return cls(radius=get("radius"), mass=get("mass"), inertia=get("inertia"), shape=get("shape"),
                   vertices=get("vertices"), n_vertices=get("n_vertices"))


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
    j0 = (c * (p[:, 0] ** 2 + p[:, 0] * q[:, 0] + q[:, 0] ** 2
               + p[:, 1] ** 2 + p[:, 1] * q[:, 1] + q[:, 1] ** 2)).sum() / 12.0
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
        verts[i, len(v):] = b[-1]  # padding repeats the last vertex (never read by the engine)
        nv[i] = len(v)
        mass[i] = density * thickness * area
        inertia[i] = density * thickness * j
        radius[i] = np.sqrt((b**2).sum(axis=1)).max()
    return Grains(radius=radius, mass=mass, inertia=inertia, shape=np.full(n, POLYGON, np.int8),
                  vertices=verts, n_vertices=nv)


def random_polygon_vertices(diameters, rng: np.random.Generator, *, elongation: float = 1.0,
                            n_min: int = 5, n_max: int = 8, jitter: float = 0.3) -> list[np.ndarray]:
    """Vertices of random convex polygons inscribed in each diameter (the law in the module
    docstring); ``elongation`` 1 gives polygons without preferential direction."""
    d = np.asarray(diameters, dtype=np.float64)
    n = len(d)
    counts = rng.integers(n_min, n_max + 1, size=n)
    phi0 = rng.uniform(0.0, 2 * np.pi, size=n)
    psi = rng.uniform(0.0, np.pi, size=n)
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


def make_grains(shape: str, diameters, density: float, thickness: float, rng: np.random.Generator,
                *, elongation: float = 3.0, n_min: int = 5, n_max: int = 8, jitter: float = 0.3) -> Grains:
    """Grains of one of :data:`SHAPES` with the given diameters."""
    if shape == "disk":
        return disks(0.5 * np.asarray(diameters), density, thickness)
    lam = elongation if shape == "elongated" else 1.0
    return polygons(random_polygon_vertices(diameters, rng, elongation=lam, n_min=n_min, n_max=n_max,
                                            jitter=jitter), density, thickness)


def uniform_diameters(n: int, d_min: float, d_max: float, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(d_min, d_max, size=n)


def lattice_capacity(width: float, height: float, spacing: float) -> int:
    return int(width // spacing) * int(height // spacing)


def lattice_box(n: int, aspect_ratio: float, spacing: float) -> tuple[int, int]:
    """Columns and rows of the smallest lattice of about the given aspect ratio holding n."""
    nx = max(1, math.ceil(math.sqrt(n / aspect_ratio)))
    ny = math.ceil(n / nx)
    return nx, ny


def jittered_lattice(
    n: int, d_max: float, gap: float, aspect_ratio: float, rng: np.random.Generator,
    width: float | None = None,
) -> tuple[np.ndarray, tuple[float, float]]:
    """Centres of n grains in a box [0, W] × [0, H]; returns (positions (n,2), (W, H))."""
    a = d_max * (1.0 + gap)
    if width is None:
        nx, ny = lattice_box(n, aspect_ratio, a)
        W, H = nx * a, ny * a
    else:
        W, H = width, width * aspect_ratio
        nx, ny = int(W // a), int(H // a)
        if nx * ny < n:
            raise ValueError(f"n_grains = {n}: at most {nx * ny} fit a {W:g} m × {H:g} m box")
    cells = rng.permutation(nx * ny)[:n]
    cells.sort()  # row-major order: spatially coherent memory layout
    ix, iy = cells % nx, cells // nx
    jitter = 0.5 * (a - d_max)
    x = (ix + 0.5) * a + rng.uniform(-jitter, jitter, n)
    y = (iy + 0.5) * a + rng.uniform(-jitter, jitter, n)
    return np.column_stack([x, y]), (W, H)
