"""The walls' geometry, shared by both engines: four rigid, axis-aligned walls around the sample,
fixed, driven, servo-controlled, or isotropic.

Walls are numbered LEFT, RIGHT, BOTTOM, TOP; ``pos`` holds x of the lateral walls and y of the
horizontal ones; each wall's normal points into the sample. ``speed`` is the wall's inward
speed (positive towards the sample). How an engine moves its walls and makes their contacts is
its own: the DEM's springs and servo in :mod:`gkin.engines.dem.walls`, contact dynamics' wall
bodies in :mod:`gkin.engines.cd.bodies`.
"""

import numpy as np
import taichi as ti

LEFT, RIGHT, BOTTOM, TOP = 0, 1, 2, 3
WALLS = (LEFT, RIGHT, BOTTOM, TOP)
FIXED, VELOCITY, SERVO, ISOTROPIC = 0, 1, 2, 3

# The one table of the walls' geometry: every other statement of it is derived from these.
NORMALS = ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0))  # inward normal of each wall
AXIS = tuple(0 if nx != 0.0 else 1 for nx, _ in NORMALS)  # the coordinate a wall's position is
SIGN = tuple(NORMALS[k][AXIS[k]] for k in WALLS)  # +1: the wall moves in along +axis (LEFT, BOTTOM)


def normals() -> np.ndarray:
    """(4, 2) inward normals, the rows of ``NORMALS``."""
    return np.array(NORMALS)


def box(pos) -> tuple[float, float]:
    """(W, H) of the box whose walls are at ``pos`` (left, right, bottom, top)."""
    return float(pos[RIGHT] - pos[LEFT]), float(pos[TOP] - pos[BOTTOM])


def lengths(pos) -> np.ndarray:
    """Length of each wall (the lateral walls span H, the others W)."""
    W, H = box(pos)
    return np.array([W if AXIS[k] else H for k in WALLS])


def gaps(x, pos) -> np.ndarray:
    """(N, 4) distance of the points ``x`` from each wall along its inward normal."""
    x = np.asarray(x)
    return np.column_stack([SIGN[k] * (x[:, AXIS[k]] - pos[k]) for k in WALLS])


@ti.func
def wall_normal(k):
    """Inward normal of wall k (known at compile time or not)."""
    nrm = ti.Vector([0.0, 0.0])
    for q in ti.static(WALLS):
        if k == q:
            nrm = ti.Vector(NORMALS[q])
    return nrm


@ti.func
def span(k: ti.template(), left, right, bottom, top):
    """Length of wall k in the box (left, right, bottom, top): H for the lateral walls, W otherwise."""
    out = 0.0
    if ti.static(AXIS[k] == 0):
        out = top - bottom
    else:
        out = right - left
    return out


@ti.func
def shortened(k: ti.template(), left, right, bottom, top):
    """The box length wall k shortens when it moves in: W for the lateral walls, H otherwise."""
    out = 0.0
    if ti.static(AXIS[k] == 0):
        out = right - left
    else:
        out = top - bottom
    return out
