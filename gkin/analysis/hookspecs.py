"""The extension points of gkin (pluggy project name ``"gkin"``).

A plugin is a module or object with functions marked ``@gkin.analysis.hookimpl``; each hook
returns a list of items (small frozen dataclasses from :mod:`gkin.analysis.items`). Items see
numpy arrays, never an engine.

Conventions every item follows: SI units; branch l = x_m − x_n (from n to m); rotations
counter-clockwise positive; 2D cross term e₃ × (ω r) = ω (−r_y, r_x); extension positive;
branch orientation in [0°, 180°) from the x axis (lateral), the axial direction being y.
"""

from __future__ import annotations

import pluggy

hookspec = pluggy.HookspecMarker("gkin")


# ---------------------------------------------------------------- whole-run analyses
@hookspec
def gkin_run_analyses() -> list:
    """Analyses of a whole stored run (grain rotations, sliding contacts, volumetric strain…).

    Returns a list of :class:`gkin.analysis.items.RunAnalysis`. Each has a unique ``name``, a
    ``version`` (a change of version makes ``gkin analyze`` recompute it), ``params`` (a dict
    recorded with the result) and ``compute(run) -> dict[str, (dims, ndarray)]``, given a
    :class:`gkin.store.Run`; the result is stored under the run's ``analysis/<name>/``.
    """
