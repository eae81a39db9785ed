"""The extension points of gkin (pluggy project name ``"gkin"``).

A plugin is a module (or object) with functions marked ``@gkin.analysis.hookimpl`` whose names
are the hooks below; each returns a list of items from :mod:`gkin.analysis.items`. Items see
numpy arrays and the :class:`~gkin.analysis.increment.Increment` / :class:`~gkin.store.Run`
readers, never an engine. The built-ins (``gkin.analysis.neighbours``, ``.variables``,
``.estimators``, ``.statistics``) are registered through these same hooks.

Conventions every item follows: SI units; pairs (n, m) with branch l = x_m − x_n (from n to m);
rotations counter-clockwise positive, radians; 2D cross term e₃ × (ω r) = ω (−r_y, r_x);
extension positive; branch orientation in [0°, 180°) from the x axis (lateral), the axial
direction being y.

Parameters: every callable of an item is called with the item's ``params`` as keyword
arguments (``NeighbourDefinition("distance", lambda inc, a: ..., params={"a": 0.1})``), so what
is recorded is what is computed; a changed parameter changes the item's signature and its
entries are recomputed.

Refusals: an item that cannot compute (too few or collinear branches, no local array…) raises
``ValueError`` with the reason; its entry is stored ``failed`` with that message and the other
entries go on. A per-grain field puts NaN where it is undefined (gkin counts them).

Lifecycle: the manager adds these specs, registers the built-ins, loads the entry points of
group ``"gkin"`` and any module named on the command line or in the workflow's
``[analysis] modules``, then checks that every hook implemented exists (a misspelt hook fails at
start-up). Each hook is called once per evaluation; its items are combined and evaluated on
every increment of every complete run (:mod:`gkin.analysis.evaluate`).
"""

from __future__ import annotations

import pluggy

from gkin.analysis.items import LocalVariable, NeighbourDefinition, RunAnalysis, StrainEstimator

hookspec = pluggy.HookspecMarker("gkin")


# ---------------------------------------------------------------- increments
@hookspec
def gkin_neighbour_definitions(gkin_version: str) -> list[NeighbourDefinition]:
    """Neighbour definitions: which pairs of grains carry a local variable.

    Returns a list of :class:`~gkin.analysis.items.NeighbourDefinition`. ``pairs(inc)`` receives
    an Increment and returns an (M, 2) integer array of pairs (n, m), n < m, each once, of the
    configuration of frame ``inc.a``. Set ``contacts=True`` only for the stored contacts.
    Must scale as O(N log N) or better.
    """


@hookspec
def gkin_local_variables(gkin_version: str) -> list[LocalVariable]:
    """Local kinematic variables δl (m) for pairs over an increment.

    Returns a list of :class:`~gkin.analysis.items.LocalVariable`. ``compute(inc, pairs)``
    receives an Increment and (M, 2) pairs (n, m) and returns (M, 2): the relative displacement
    of m with respect to n that the variable stands for. ``contacts_only=True`` marks a variable
    defined on contact pairs only (it is then paired with contact neighbour definitions only).
    """


@hookspec
def gkin_strain_estimators(gkin_version: str) -> list[StrainEstimator]:
    """Strain estimators: the displacement gradient δa (2×2, dimensionless) of an increment.

    Returns a list of :class:`~gkin.analysis.items.StrainEstimator`, each with either
    ``pairs(l, dl)`` — branches (M, 2) and local variables (M, 2) of one neighbour definition and
    variable — or ``frame(inc)``. δε = (δa + δaᵀ)/2, extension positive. Optional
    ``per_triangle`` / ``per_grain`` return fields that are stored too.
    """


# ---------------------------------------------------------------- whole runs
@hookspec
def gkin_run_analyses(gkin_version: str) -> list[RunAnalysis]:
    """Analyses of a whole stored run (grain rotations, sliding contacts, volumetric strain…).

    Returns a list of :class:`~gkin.analysis.items.RunAnalysis`. ``compute(run)`` receives a
    :class:`gkin.store.Run` and returns ``{name: (dimension names, ndarray)}``, stored under the
    run's ``analysis/<label>/``.
    """
