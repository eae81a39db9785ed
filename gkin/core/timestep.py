"""Contact stiffnesses from the configured convention, and the critical time step.

Stiffness convention (PFC2D): with ``stiffness_convention = "ball"`` the configured kn, ks are
*ball* stiffnesses and a contact combines them in series, k = k₁k₂/(k₁+k₂): two balls of
1e8 N/m give a 5e7 N/m contact; a ball against a wall of stiffness k_w gives k·k_w/(k+k_w).
With ``"contact"`` the values are used as they are (LAMMPS' ``gran/hooke`` convention).

Critical time step. For two equal free disks with k_t = k_n the binding mode is the
tangential–rotational one (contact-point acceleration 3F/m per disk, 6F/m relative): ω² = 6k/m,
dt = 2/ω = 2·sqrt(m/(6k)). A grain of a dense packing has more contacts: the largest
eigenfrequency of the periodic triangular lattice (Z = 6, the densest 2D packing of equal disks;
Bloch waves over translations and rotations, tested) is ω² = 24 k/m = 4 Z k/m. The limit used is
that one, dt_c = 2·sqrt(m_min / (4·Z_max·k_max)) with Z_max = 6: half the one-contact estimate. A run uses dt = safety · dt_c with safety ≤ ``MAX_SAFETY`` = 0.5 (an error beyond).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class ContactStiffness:
    kn: float  # grain–grain normal contact stiffness, N/m
    ks: float  # grain–grain shear contact stiffness, N/m
    wall_kn: float  # grain–wall normal, N/m
    wall_ks: float  # grain–wall shear, N/m


def _series(a: float, b: float) -> float:
    return a * b / (a + b)


def contact_stiffness(contact) -> ContactStiffness:
    """Contact stiffnesses from a :class:`gkin.core.config.Contact` section."""
    if contact.stiffness_convention == "ball":
        return ContactStiffness(
            kn=_series(contact.kn, contact.kn),
            ks=_series(contact.ks, contact.ks),
            wall_kn=_series(contact.kn, contact.wall_kn),
            wall_ks=_series(contact.ks, contact.wall_ks),
        )
    return ContactStiffness(contact.kn, contact.ks, contact.wall_kn, contact.wall_ks)


Z_MAX = 6  # contacts of a grain in the densest 2D packing (triangular lattice)
MAX_SAFETY = 0.5  # dt ≤ MAX_SAFETY · dt_c


def critical_time_step(cfg) -> float:
    """dt_c = 2 sqrt(m_min / (4 Z_max k_max)), m_min the lightest disk (per unit thickness × t)."""
    s = cfg.sample
    m_min = s.density * math.pi * (0.5 * s.d_min) ** 2 * s.thickness
    k = contact_stiffness(cfg.contact)
    k_max = max(k.kn, k.ks, k.wall_kn, k.wall_ks)
    return 2.0 * math.sqrt(m_min / (4.0 * Z_MAX * k_max))


def time_step(cfg) -> float:
    """The time step of a run: the forced one, or safety · dt_c."""
    if cfg.time.dt is not None:
        return cfg.time.dt
    return cfg.time.safety * critical_time_step(cfg)
