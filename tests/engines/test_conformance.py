"""One engine contract, executable: every check runs on both engines (the soft-contact DEM and
contact dynamics), from a frame of a stored biaxial test of the same small sample, through the
protocol's own calls (restore, set_condition, advance, state, contacts).

- blocked rotation gives zero spin, and rotations stay where they were (free grains do turn);
- bonded contacts are never lost, never slip;
- restoring frame k and advancing one frame interval gives frame k + 1, bit for bit (the DEM;
  contact dynamics not yet: a strict xfail below says why);
- what the protocol reads from an engine is the typed record the store keeps (Frame).

A check is a function that raises AssertionError: the last tests plant a bug in either engine
(spin left free under "blocked", bonds not made under "bonded") and see the checks fail.
"""

from __future__ import annotations

from contextlib import contextmanager

import numpy as np
import pytest
from conftest import CD_SMALL, small_config

import gkin
from gkin.core.frame import Contacts, Frame, GrainState, WallContacts, WallState
from gkin.core.mechanics import at_coulomb_limit
from gkin.engines.shared.biaxial import BiaxialTest

ENGINES = {"dem": ({}, "small_store"), "cd": (CD_SMALL, "cd_store")}
STEPS = 400  # steps of each check under a rotation condition


class Frames:
    """A frame sink that keeps the frames in memory."""

    def __init__(self):
        self.frames: list[Frame] = []

    def begin(self, grains, reference) -> None:
        pass

    def write_frame(self, frame: Frame) -> None:
        self.frames.append(frame)


@pytest.fixture(params=list(ENGINES), scope="module")
def stored(request):
    """(engine name, its config overrides, the stored run) for each engine."""
    over, fixture = ENGINES[request.param]
    path, rid = request.getfixturevalue(fixture)
    return request.param, over, gkin.open(path).run(rid)


@contextmanager
def restored(over, run, k: int):
    """The biaxial test of ``run`` restored at its frame k, walls set for compression (its system
    released afterwards)."""
    t = BiaxialTest(small_config(**over))
    try:
        t.restore(run.grains(), run.attrs["reference"], run.state(k))
        yield t
    finally:
        t.release()


# ------------------------------------------------------------------ the checks
def check_blocked(t: BiaxialTest, steps: int = STEPS) -> None:
    """Under "blocked": every spin zero and every rotation unchanged over ``steps``."""
    t.sys.set_condition("blocked")
    rot0 = np.array(t.sys.state().rotation)
    t.sys.advance(steps)
    st = t.sys.state()
    assert np.all(np.asarray(st.spin) == 0.0), f"blocked: |spin| up to {np.abs(st.spin).max():.3g} rad/s"
    np.testing.assert_array_equal(st.rotation, rot0, err_msg="blocked: rotations moved")


def check_free_turns(t: BiaxialTest, steps: int = STEPS) -> None:
    """Under "free" some grains turn (a blocked check that passes because nothing ever turns
    would tell nothing)."""
    t.sys.set_condition("free")
    rot0 = np.array(t.sys.state().rotation)
    t.sys.advance(steps)
    assert np.abs(np.asarray(t.sys.state().rotation) - rot0).max() > 0, "free: no grain turned"


def check_bonded(t: BiaxialTest, steps: int = STEPS) -> None:
    """Under "bonded": a bond at every contact present, and after ``steps`` every one of them
    still bonded and none slipping."""
    t.sys.advance(1)  # the restored configuration's contacts
    before = {tuple(p) for p in np.asarray(t.sys.contacts().pair)}
    n_bonds = t.sys.set_condition("bonded")
    assert n_bonds >= len(before) > 0, f"bonded: {n_bonds} bonds for {len(before)} contacts"
    t.sys.advance(steps)
    c = t.sys.contacts()
    bonded = np.asarray(c.bonded, bool)
    after = {tuple(p) for p in np.asarray(c.pair)[bonded]}
    lost = before - after
    assert not lost, f"bonded: {len(lost)} of {len(before)} bonds lost"
    assert not np.any(np.asarray(c.slipping)[bonded]), "bonded: a bond slips"


def check_restart(t: BiaxialTest, run, k: int) -> None:
    """From frame k under the run's own condition, one frame interval gives the stored frame k+1."""
    t.sys.set_condition(run.params["compression"]["condition"])
    sink = Frames()
    t.run_frames(sink, 1, t.steps_per_frame(run.params["compression"]["frame_every"]), {})
    got, want = sink.frames[1], run.frame(k + 1)
    assert got.step == int(want["step"]), (got.step, want["step"])
    for name in ("position", "velocity", "rotation", "spin", "walls", "wall_force"):
        np.testing.assert_allclose(getattr(got, name), want[name], rtol=0, atol=0, err_msg=name)


def check_typed_records(t: BiaxialTest) -> None:
    """The engine answers in the typed records of gkin.core.frame (no bare dicts at the
    boundary): state() a GrainState, wall_state() a WallState, contacts() a Contacts whose
    sliding is the Coulomb limit at the μ set now, wall_contacts() a WallContacts; the protocol's
    frame is a Frame built of them."""
    sys = t.sys
    sys.advance(1)
    st, ws, c, wc = sys.state(), sys.wall_state(), sys.contacts(), sys.wall_contacts()
    assert isinstance(st, GrainState) and isinstance(ws, WallState), (type(st), type(ws))
    assert isinstance(c, Contacts) and isinstance(wc, WallContacts), (type(c), type(wc))
    assert len(st.position) == sys.n and len(c) > 0 and len(wc) > 0
    np.testing.assert_array_equal(c.sliding, at_coulomb_limit(c.fn, c.ft, sys.friction, c.bonded))
    assert sys.friction == t.cfg.contact.friction  # the compression's μ, set by the protocol
    fr = t.frame()
    assert isinstance(fr, Frame) and isinstance(fr.contacts, Contacts) and isinstance(fr.wall_contacts, WallContacts)
    assert fr.n_grains == sys.n


# ------------------------------------------------------------------ both engines pass
def test_blocked_rotation_gives_zero_spin(stored):
    _, over, run = stored
    with restored(over, run, 4) as t:
        check_blocked(t)


def test_free_rotation_turns_grains(stored):
    _, over, run = stored
    with restored(over, run, 4) as t:
        check_free_turns(t)


def test_bonded_contacts_are_never_lost(stored):
    _, over, run = stored
    with restored(over, run, 4) as t:
        check_bonded(t)


def test_restoring_frame_k_and_advancing_gives_frame_k_plus_1(stored, request):
    name, over, run = stored
    if name == "cd":
        # a known gap of the contract, kept visible (strict: this fails the day it is closed): a
        # contact-dynamics restart converges to another solution within the tolerance, which the
        # packing amplifies (positions off by up to 5 % of a diameter after one frame of this
        # sample). Frames store forces as means over the last average_steps steps, so the warm
        # start is not the last step's; and the grain-wall impulses are not restored at all
        # (ContactDynamics.restore_contacts sets the pairs' only: its wall history starts at
        # zero), so even with average_steps = 1 the restart differs (up to 9 % of a diameter).
        request.applymarker(pytest.mark.xfail(strict=True, reason="a CD restart is not a continuation"))
    with restored(over, run, 3) as t:
        check_restart(t, run, 3)


def test_the_protocol_reads_typed_records(stored):
    _, over, run = stored
    with restored(over, run, 2) as t:
        check_typed_records(t)


# ------------------------------------------------------------------ planted bugs are caught
class _Planted:
    """An engine system with one planted bug in its rotation conditions: everything else is the
    real engine's."""

    def __init__(self, sys, bug: str):
        self._sys, self._bug = sys, bug

    def __getattr__(self, name):
        return getattr(self._sys, name)

    def set_condition(self, condition: str):
        if self._bug == "spin under blocked" and condition == "blocked":
            return self._sys.set_condition("free")
        if self._bug == "bonds not made" and condition == "bonded":
            self._sys.set_condition("free")
            return len(self._sys.contacts().pair)  # it says it bonded them all
        return self._sys.set_condition(condition)


@pytest.mark.parametrize(
    "bug, check", [("spin under blocked", check_blocked), ("bonds not made", check_bonded)], ids=["spin", "bonds"]
)
def test_a_planted_bug_fails_the_check(stored, bug, check):
    _, over, run = stored
    with restored(over, run, 4) as t:
        real = t.sys
        try:
            t.sys = _Planted(real, bug)
            with pytest.raises(AssertionError):
                check(t)
        finally:
            t.sys = real  # the real system is the one released
