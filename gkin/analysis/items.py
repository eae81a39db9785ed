"""The small frozen dataclasses that plugins register through the hooks (see hookspecs)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Optional


def _label(name: str, params: dict) -> str:
    if not params:
        return name
    return f"{name}(" + ",".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in params.items()) + ")"


@dataclass(frozen=True)
class NeighbourDefinition:
    """``pairs(inc) -> (M,2) int`` pairs (n, m) of frame a, n < m, each once."""

    name: str
    pairs: Callable[..., Any]
    params: dict[str, Any] = field(default_factory=dict)
    contacts: bool = False  # True: these are the contacts (contact-only variables may use them)
    version: str = "1"
    doc: str = ""

    @property
    def label(self) -> str:
        return _label(self.name, self.params)


@dataclass(frozen=True)
class LocalVariable:
    """``compute(inc, pairs) -> (M,2)`` the local kinematic variable δl of each pair, m."""

    name: str
    compute: Callable[..., Any]
    contacts_only: bool = False  # defined for contact pairs only (e.g. eq. 1)
    params: dict[str, Any] = field(default_factory=dict)
    version: str = "1"
    doc: str = ""

    @property
    def label(self) -> str:
        return _label(self.name, self.params)


@dataclass(frozen=True)
class StrainEstimator:
    """A displacement-gradient estimator (2×2, dimensionless increment).

    Exactly one of ``pairs(l, dl)`` (from branches and local variables of one neighbour
    definition) or ``frame(inc)`` (from the increment itself: walls, triangulations…) is given.
    ``per_triangle(inc)`` optionally returns (simplices, areas, gradients) for a field.
    """

    name: str
    pairs: Optional[Callable[..., Any]] = None
    frame: Optional[Callable[..., Any]] = None
    per_triangle: Optional[Callable[..., Any]] = None
    per_grain: Optional[Callable[..., Any]] = None  # (inc) -> (N,) field, e.g. D²min
    params: dict[str, Any] = field(default_factory=dict)
    version: str = "1"
    doc: str = ""

    @property
    def label(self) -> str:
        return _label(self.name, self.params)


@dataclass(frozen=True)
class RunAnalysis:
    """A whole-run analysis: ``compute(run) -> {array name: (dimension names, array)}``."""

    name: str
    compute: Callable[..., dict]
    version: str = "1"
    params: dict[str, Any] = field(default_factory=dict)
    doc: str = ""

    @property
    def label(self) -> str:
        return self.name  # one per name; its parameters are recorded with the result
