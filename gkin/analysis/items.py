"""The small frozen dataclasses that plugins register through the hooks (see hookspecs).

Every callable of an item receives the item's ``params`` as keyword arguments (the methods below
are how gkin calls them), so an item computes with exactly the parameters it records: changing
one changes the item's signature, and ``gkin analyze`` recomputes it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from gkin.errors import InputError


class ItemError(InputError):
    """An item made against its contract (one line naming the item and what is allowed)."""


def _check(kind: str, item, callables: tuple[str, ...]) -> None:
    if not isinstance(item.name, str) or not item.name.strip():
        raise ItemError(f"{kind} name = {item.name!r}: must be a non-empty string")
    if not isinstance(item.params, dict) or not all(isinstance(k, str) for k in item.params):
        raise ItemError(f"{kind} {item.name!r}: params = {item.params!r} must be a dict with str keys")
    for attr in callables:
        f = getattr(item, attr)
        if f is not None and not callable(f):
            raise ItemError(f"{kind} {item.name!r}: {attr} = {f!r} is not callable")


ROTATION_KINDS = ("none", "contact_point", "contact_point_linear")


def _names(kind: str, item, attr: str) -> None:
    v = getattr(item, attr)
    if isinstance(v, str) or not all(isinstance(x, str) for x in v):
        raise ItemError(f"{kind} {item.name!r}: {attr} = {v!r} must be a tuple of item names")
    object.__setattr__(item, attr, tuple(v))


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
    # a brute-force statement of the rule, reference(positions, radii, **params) -> pairs, that
    # gkin.testing compares the definition with pair for pair
    reference: Callable[..., Any] | None = None

    def __post_init__(self):
        _check("neighbour definition", self, ("pairs", "reference"))
        if self.pairs is None:
            raise ItemError(f"neighbour definition {self.name!r}: pairs= is required")

    def pairs_with(self, var) -> bool:
        """Whether local variable ``var`` is evaluated on this definition's pairs."""
        if var.contacts_only and not self.contacts:
            return False
        return not var.neighbours or self.name in var.neighbours

    @property
    def label(self) -> str:
        return _label(self.name, self.params)

    def find(self, inc):
        return self.pairs(inc, **self.params)


@dataclass(frozen=True)
class LocalVariable:
    """``compute(inc, pairs) -> (M,2)`` the local kinematic variable δl of each pair, m."""

    name: str
    compute: Callable[..., Any]
    contacts_only: bool = False  # defined for contact pairs only (e.g. eq. 1)
    params: dict[str, Any] = field(default_factory=dict)
    version: str = "1"
    doc: str = ""
    # how δl depends on the grains' rotations (what gkin.testing checks it against): a preset,
    # "none" (the centres' δu_m − δu_n), "contact_point" (eq. 1, exact finite rotations) or
    # "contact_point_linear" (eq. 1 to first order); or a callable (inc, pairs) -> (M, 2) giving
    # the δl the variable means under per-grain rigid motions (an affine field of the centres
    # and finite rotations of every grain), e.g. a variable anchored at the branch's midpoint
    rotations: str | Callable[..., Any] = "none"
    neighbours: tuple[str, ...] = ()  # names of the neighbour definitions it pairs with (empty: all)

    def __post_init__(self):
        _check("local variable", self, ("compute",))
        if self.compute is None:
            raise ItemError(f"local variable {self.name!r}: compute= is required")
        if not callable(self.rotations) and self.rotations not in ROTATION_KINDS:
            raise ItemError(
                f"local variable {self.name!r}: rotations = {self.rotations!r}, must be one of "
                f"{', '.join(ROTATION_KINDS)}, or a callable (inc, pairs) -> the expected δl"
            )
        _names("local variable", self, "neighbours")

    @property
    def label(self) -> str:
        return _label(self.name, self.params)

    def evaluate(self, inc, pairs):
        return self.compute(inc, pairs, **self.params)


@dataclass(frozen=True)
class StrainEstimator:
    """A displacement-gradient estimator (2×2, dimensionless increment).

    Exactly one of ``pairs(l, dl)`` (from branches and local variables of one neighbour
    definition) or ``frame(inc)`` (from the increment itself: walls, triangulations…) is given.
    ``per_triangle(inc)`` optionally returns (simplices, areas, gradients) for a field,
    ``per_grain(inc)`` an (N,) field (NaN where it is undefined for a grain).
    """

    name: str
    pairs: Callable[..., Any] | None = None
    frame: Callable[..., Any] | None = None
    per_triangle: Callable[..., Any] | None = None
    per_grain: Callable[..., Any] | None = None  # (inc) -> (N,) field, e.g. D²min
    params: dict[str, Any] = field(default_factory=dict)
    version: str = "1"
    doc: str = ""
    # the relative error it makes on an affine field of an isotropic random packing (what
    # gkin.testing holds it to): 0 for an estimator exact on affine fields
    affine_error: float = 0.0
    diagonal_only: bool = False  # sees normal strains only (e.g. from axis-aligned walls)
    symmetric: bool = False  # returns the strain only (a symmetric gradient, no rotation)
    # pairs estimators fitting δl ≈ δa l by least squares: weights(l) -> (M,) the weight of each
    # pair, so that gkin.testing computes the fit's answer itself on fields that are not affine
    weights: Callable[..., Any] | None = None
    neighbours: tuple[str, ...] = ()  # pairs estimators: the neighbour definitions it takes (empty: all)
    variables: tuple[str, ...] = ()  # pairs estimators: the local variables it takes (empty: all)

    def __post_init__(self):
        _check("strain estimator", self, ("pairs", "frame", "per_triangle", "per_grain", "weights"))
        if self.weights is not None and self.pairs is None:
            raise ItemError(f"strain estimator {self.name!r}: weights= is a pairs estimator's (its least squares)")
        if (self.pairs is None) == (self.frame is None):
            got = "both" if self.pairs is not None else "neither"
            raise ItemError(f"strain estimator {self.name!r}: give exactly one of pairs= or frame= (got {got})")
        if self.pairs is not None and (self.per_grain is not None or self.per_triangle is not None):
            raise ItemError(
                f"strain estimator {self.name!r}: per_grain= / per_triangle= fields need frame= "
                "(they are evaluated on the increment)"
            )
        if not (isinstance(self.affine_error, (int, float)) and 0.0 <= self.affine_error < 1.0):
            raise ItemError(f"strain estimator {self.name!r}: affine_error = {self.affine_error!r}, must be in [0, 1)")
        _names("strain estimator", self, "neighbours")
        _names("strain estimator", self, "variables")
        if self.frame is not None and (self.neighbours or self.variables):
            raise ItemError(f"strain estimator {self.name!r}: neighbours= / variables= apply to pairs estimators only")

    @property
    def label(self) -> str:
        return _label(self.name, self.params)

    def takes(self, nd, var) -> bool:
        """Whether this pairs estimator is evaluated on neighbour definition ``nd`` and variable ``var``."""
        return (not self.neighbours or nd.name in self.neighbours) and (
            not self.variables or var.name in self.variables
        )

    def from_pairs(self, l, dl):
        assert self.pairs is not None, f"{self.label}: no pairs= form"
        return self.pairs(l, dl, **self.params)

    def from_frame(self, inc):
        assert self.frame is not None, f"{self.label}: no frame= form"
        return self.frame(inc, **self.params)

    def grain_field(self, inc):
        assert self.per_grain is not None, f"{self.label}: no per_grain= form"
        return self.per_grain(inc, **self.params)

    def triangle_field(self, inc):
        assert self.per_triangle is not None, f"{self.label}: no per_triangle= form"
        return self.per_triangle(inc, **self.params)


@dataclass(frozen=True)
class RunAnalysis:
    """A whole-run analysis: ``compute(run) -> {array name: (dimension names, array)}``."""

    name: str
    compute: Callable[..., dict]
    version: str = "1"
    params: dict[str, Any] = field(default_factory=dict)
    doc: str = ""

    def __post_init__(self):
        _check("run analysis", self, ("compute",))
        if self.compute is None:
            raise ItemError(f"run analysis {self.name!r}: compute= is required")

    @property
    def label(self) -> str:
        return self.name  # one per name; its parameters are recorded with the result

    def evaluate(self, run):
        return self.compute(run, **self.params)
