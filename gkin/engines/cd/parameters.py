"""The contact-dynamics kernels' named parameters, state and diagnostics, and the contact slots.

A contact of a step remembers where its impulses live between steps (the warm start and the
averaging window's sums) as one integer *slot*: point s (0, 1) of pair k of the neighbour list,
or point s (0 … ``WALL_SLOTS`` − 1) of grain i against wall kw. :func:`encode_slot`,
:func:`encode_wall_slot` and :func:`decode_slot` are the only code that knows the packing.
"""

import taichi as ti

from gkin.engines.shared.slots import Slots

SWEEP_ORDERS = ("forward", "backward", "alternating", "shuffled")
FORWARD, BACKWARD, ALTERNATING, SHUFFLED = (SWEEP_ORDERS.index(o) for o in SWEEP_ORDERS)

# float parameters
PRM = Slots(
    "DT",
    "THETA",
    "GX",
    "GY",
    "MU",
    "MU_W",
    "RESTITUTION",
    "ALERT",
    "TOL",
    "THICK",
    "UMAX",
    "SCALE",
    "GROW",
    "CORRECTION",
    "ERATE",
    "OUTWARD",
    "P_ISO",
    "MAX_PEN",
    "REACH",
)
# integer state
IST = Slots(
    "CONDITION",
    "REBUILD",
    "ERROR",
    "STEP",
    "NC",
    "ITER",
    "ORDER",
    "MAXIT",
    "CHECK",
    "AVG_COUNT",
    "N_ACTIVE",
    "GO",
    "NX",
    "NY",
    "DONE",
)
# diagnostics: last step (residual, iterations) and sums over the steps of a chunk
DIAG = Slots("UNBAL", "SUMFN", "NCONTACT", "KE", "SLIDING", "RES", "ITSUM", "STEPS", "UNCONV")

ERR_OVERFLOW, ERR_CONTACTS, ERR_THREADS = 1, 2, 3
# how a phase shared between kernels adds up what several contacts or bodies share (a wall's
# force, the diagnostics, the contact list's length): one thread in order; each of the threads
# kernel's threads its own part, added in thread order after the phase; atomics (the GPU's)
SERIAL, PER_THREAD, ATOMIC = 0, 1, 2
PAIR_SLOTS = 2  # contact points per grain pair (two polygons' parallel faces)
WALL_SLOTS = 2  # contact points per grain and wall (a polygon's flat face: two)


@ti.func
def encode_slot(k, s):
    """Point s of pair k of the neighbour list (≥ 0)."""
    return PAIR_SLOTS * k + s


@ti.func
def encode_wall_slot(i, kw, s):
    """Point s of grain i against wall kw (< 0)."""
    return -1 - (4 * i + kw) * WALL_SLOTS - s


@ti.func
def decode_slot(src):
    """(wall, owner, s): wall −1 and owner the pair k for a grain pair; else the wall kw and the
    grain i; s the point."""
    wall, owner, s = -1, 0, 0
    if src >= 0:
        owner = src // PAIR_SLOTS
        s = src % PAIR_SLOTS
    else:
        q = -1 - src
        owner = q // (4 * WALL_SLOTS)
        wall = (q // WALL_SLOTS) % 4
        s = q % WALL_SLOTS
    return wall, owner, s


def decode_slots(src):
    """:func:`decode_slot` of an array (host side): (wall, owner, s) arrays."""
    import numpy as np

    src = np.asarray(src, dtype=np.int64)
    q = -1 - src
    pair = src >= 0
    wall = np.where(pair, -1, (q // WALL_SLOTS) % 4)
    owner = np.where(pair, src // PAIR_SLOTS, q // (4 * WALL_SLOTS))
    s = np.where(pair, src % PAIR_SLOTS, q % WALL_SLOTS)
    return wall, owner, s
