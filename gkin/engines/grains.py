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


@dataclass(frozen=True)
class Grains:
    radius: np.ndarray  # (N,) m
    mass: np.ndarray  # (N,) kg
    inertia: np.ndarray  # (N,) kg m²

    @property
    def n(self) -> int:
        return len(self.radius)


def disks(radius, density: float, thickness: float = 1.0) -> Grains:
    r = np.asarray(radius, dtype=np.float64)
    m = density * math.pi * r**2 * thickness
    return Grains(radius=r, mass=m, inertia=0.5 * m * r**2)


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
