"""An increment: two frames a < b of one run, as numpy arrays (what every analysis sees).

Displacements and rotation increments are frame b minus frame a; the configuration (positions,
contacts, branch vectors) is that of frame a. Rotations are counter-clockwise positive, radians,
and not wrapped (a grain that turned 400° between a and b has rotation 6.98). Velocities and
spins are those stored at frame a; ``duration`` is t_b − t_a.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gkin.errors import InputError


def increment_axial_strain(ea, a, b) -> np.ndarray:
    """The axial strain of increments (a, b) in the configuration they start from, ΔH/H_a =
    (ε_b − ε_a)/(1 − ε_a), ε = (H₀ − H)/H₀ the stored engineering strain: what the boundary's
    δa_yy and the local δl/|l_a| of an increment are relative to. Per unit of it the continuum's
    normal curve is −1 at 90° in every increment; per unit Δε_a it would drift as 1/(1 − ε_a),
    to −1.24 at 20 % (the figures' and the convergence analysis' normalisation)."""
    ea = np.asarray(ea, dtype=float)
    a, b = np.asarray(a, dtype=np.int64), np.asarray(b, dtype=np.int64)
    return (ea[b] - ea[a]) / (1.0 - ea[a])


@dataclass(frozen=True)
class Increment:
    run_id: str
    a: int
    b: int
    position: np.ndarray  # (N,2) at frame a, m
    displacement: np.ndarray  # (N,2) x_b − x_a, m
    rotation: np.ndarray  # (N,) θ_b − θ_a, rad
    radius: np.ndarray  # (N,) m
    contacts: dict = field(default_factory=dict)  # contacts of frame a (store layout)
    contacts_b: dict = field(default_factory=dict)  # contacts of frame b
    strain_a: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))  # wall strain at a
    strain_b: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))
    walls_a: np.ndarray = field(default_factory=lambda: np.zeros(4))  # wall positions at a
    walls_b: np.ndarray = field(default_factory=lambda: np.zeros(4))
    axial_strain: tuple[float, float] = (0.0, 0.0)
    velocity: np.ndarray | None = None  # (N,2) at frame a, m/s
    spin: np.ndarray | None = None  # (N,) at frame a, rad/s
    duration: float = 0.0  # t_b − t_a, s

    @property
    def n(self) -> int:
        return len(self.radius)

    @staticmethod
    def from_run(run, a: int, b: int) -> Increment:
        """Frames a and b of a stored run (:func:`from_run`)."""
        return from_run(run, a, b)

    def contact_pairs(self) -> np.ndarray:
        """Pairs (n, m) of the contacts of frame a; branch l = x_m − x_n."""
        return np.asarray(self.contacts.get("pair", np.zeros((0, 2), np.int32)), dtype=np.int64)

    def branches(self, pairs: np.ndarray) -> np.ndarray:
        """Branch vectors l = x_m − x_n at frame a, (M,2)."""
        pairs = np.asarray(pairs)
        return self.position[pairs[:, 1]] - self.position[pairs[:, 0]]


class IncrementError(InputError):
    """An increment that cannot be formed (frames out of order)."""


def from_run(run, a: int, b: int) -> Increment:
    """The increment between frames a and b of a stored :class:`gkin.store.Run`."""
    a, b = run.frame_index(a, "frame a"), run.frame_index(b, "frame b")
    if not a < b:
        raise IncrementError(f"frames = ({a}, {b}) of run {run.id}: need a < b")
    fa, fb = run.frame(a), run.frame(b)
    return Increment(
        run_id=run.id,
        a=a,
        b=b,
        position=fa["position"],
        displacement=fb["position"] - fa["position"],
        rotation=fb["rotation"] - fa["rotation"],
        radius=run.grains()["radius"],
        contacts=run.contacts(a),
        contacts_b=run.contacts(b),
        strain_a=fa["strain"],
        strain_b=fb["strain"],
        walls_a=fa["walls"],
        walls_b=fb["walls"],
        axial_strain=(float(fa["axial_strain"]), float(fb["axial_strain"])),
        velocity=fa["velocity"],
        spin=fa["spin"],
        duration=float(fb["time"] - fa["time"]),
    )
