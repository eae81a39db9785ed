"""The contact-dynamics engine in the biaxial protocol: solver convergence and ordering, the
stored diagnostics, and the cross-engine comparison with the DEM (Section 5: both codes give
very similar results in quasi-static loading)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import CD_SMALL, small_config
from helpers import check_love_weber_equals_walls

import gkin
from gkin.engines.shared.biaxial import BiaxialTest
from gkin.study import execute


def test_cd_run_is_complete_with_solver_diagnostics(cd_store):
    path, rid = cd_store
    run = gkin.open(path).run(rid)
    assert run.complete and run.attrs["engine"] == "cd"
    tol = run.params["cd"]["tolerance"]
    res = run.series("solver/residual")[1:]
    its = run.series("solver/iterations")[1:]
    assert np.all(res < tol) and np.all(its >= 1)
    # steps that hit max_iterations (a collapse of a force chain) are rare and reported
    assert run.series("solver/unconverged_steps")[1:].sum() <= 0.01 * run.attrs["timings"]["steps"]
    assert np.all(run.series("solver/mean_iterations")[1:] < run.params["cd"]["max_iterations"])
    # lateral walls hold σ₃ within 3 % at every frame (a frame's wall stress is the mean over
    # its last average_steps steps: rigid contacts' impulses jump from step to step)
    s = -run.series("stress")
    err = s[:, 0, 0] / run.params["consolidation"]["stress"] - 1
    assert np.all(np.abs(err) < 0.03), err
    # the stress recomputed from the stored contacts, walls included, is the walls' within 1 %
    check_love_weber_equals_walls(run)
    # a dense, force-carrying network at the start and the end (more contacts than grains)
    for k in (0, run.n_frames - 1):
        c = run.contacts(k)
        assert len(c["pair"]) > run.n_grains


@pytest.mark.parametrize("wall_mass", [0.01, 1.0])
def test_lateral_stress_held_at_every_frame_whatever_the_wall_mass(wall_mass, tmp_path):
    """Pressure-controlled lateral walls from 1 % to 100 % of the grains' mass: σ₃ within 3 % of
    the target at every frame, and the stored contacts' stress the walls' within 1 %."""
    cfg = small_config(
        **{**CD_SMALL, "cd": {**CD_SMALL["cd"], "wall_mass": wall_mass}}, compression={"axial_strain": 0.02}
    )
    path = str(tmp_path / "s.zarr")
    run = gkin.open(path).run(execute.run(cfg, path).run_id)
    s = -run.series("stress")
    err = s[:, 0, 0] / cfg.lateral_stress - 1
    print(f"wall mass {wall_mass}: σ₃ error per frame {np.round(err, 4)}")
    assert run.n_frames == 5 and np.all(np.abs(err) < 0.03), err
    check_love_weber_equals_walls(run)


class _Frames(list):
    """A frame sink that keeps the frames in memory."""

    def begin(self, grains, reference):
        pass

    def write_frame(self, frame):
        self.append(frame)


def mobilised_angle(stress, axial_strain, start: float = 0.03) -> float:
    """The mean mobilised friction angle asin(⟨(σ1 − σ3)/(σ1 + σ3)⟩) over the frames with
    ε_a ≥ ``start`` (the plateau): a 300-grain sample's stress ratio jumps by ±0.05 from frame
    to frame, so its maximum (the peak) mostly measures one fluctuation."""
    s = -np.asarray(stress)
    q = (s[:, 1, 1] - s[:, 0, 0]) / (s[:, 1, 1] + s[:, 0, 0])
    return math.degrees(math.asin(float(np.mean(q[np.asarray(axial_strain) >= start]))))


def test_mobilised_friction_dem_and_cd_agree(small_store):
    """The same sample — the DEM's consolidated packing, frame 0 of the stored DEM run — loaded
    the same way by both engines (I ≈ 4e-5): mean mobilised friction angles over 3–8 % within 3°.
    Measured: DEM 18.5°, CD 16.4°; on an earlier packing 17.3° and 14.7° (I ≈ 8e-5). A 300-grain
    sample's plateau moves by ~2° between two runs, so 3° is what "very similar results" can
    mean at this size; the rigid grains come out lower each time (noted, not hidden)."""
    dem = gkin.open(small_store[0]).run(small_store[1])
    cfg = small_config(**CD_SMALL)
    t = BiaxialTest(cfg)
    frames = _Frames()
    try:
        t.restore(dem.grains(), dem.attrs["reference"], dem.state(0))
        t.sys.set_condition("free")
        t.run_frames(frames, dem.n_frames - 1, t.steps_per_frame(cfg.compression.frame_every), {})
    finally:
        t.release()
    ea = dem.series("axial_strain")
    phi_cd = mobilised_angle([f.stress for f in frames[1:]], ea[1:])  # frame 0: no CD step yet
    phi_dem = mobilised_angle(dem.series("stress")[1:], ea[1:])
    print(f"mobilised friction angle over 3–8 %: DEM {phi_dem:.2f}°, CD {phi_cd:.2f}°")
    assert 10 < phi_dem < 40
    assert abs(phi_dem - phi_cd) <= 3.0, (phi_dem, phi_cd)


def _one_step(run, frame, order, tol, friction, check_every=1):
    cfg = small_config(
        **{
            **CD_SMALL,
            "cd": {
                **CD_SMALL["cd"],
                "sweep_order": order,
                "tolerance": tol,
                "max_iterations": 20000,
                "check_every": check_every,
            },
            "contact": {"friction": friction},
        }
    )
    t = BiaxialTest(cfg)
    try:
        t.restore(run.grains(), run.attrs["reference"], run.state(frame))
        t.sys.set_condition("free")
        d = t.sys.advance(1)
        assert d["residual"] < tol and d["unconverged_steps"] == 0 and d["iterations"] < 20000
        return t.sys.state().velocity, t.sys.wall_state().force
    finally:
        t.release()


@pytest.mark.parametrize("friction", [0.0, 0.3])
def test_solver_converges_and_ordering_does_not_matter(cd_store, friction):
    """From a stored state of the consolidated, loaded sample, one step with each sweep order.
    Frictionless, the step is a convex problem whose velocities are unique: the orders' velocities
    differ by what the tolerance leaves (measured: 5e-5 of the fastest grain's speed at 1e-6 on
    an earlier sample, 1.8e-4 on the sample at rest of issue 30, 3e-7 at 1e-8, 1.7e-9 at 1e-10)
    and 100× less at a 100× tighter tolerance — they converge to one solution; the walls' forces
    agree within 500× the tolerance (measured 1.8e-4 at 1e-6, 2.6e-7 at 1e-8). With friction neither velocities nor forces are unique (rigid
    grains): one step's wall forces differ by up to 7 % between orders (measured); what a frame
    stores, their mean over ``average_steps`` steps, agrees within 3 % (measured 2.2 %)."""
    path, rid = cd_store
    run = gkin.open(path).run(rid)
    if friction == 0:
        diff = {}
        for tol in (1e-6, 1e-8):
            v0, f0 = _one_step(run, 2, "forward", tol, friction)
            diff[tol] = 0.0
            for order in ("backward", "shuffled"):
                v, f = _one_step(run, 2, order, tol, friction)
                diff[tol] = max(diff[tol], float(np.abs(v - v0).max()))
                np.testing.assert_allclose(f, f0, rtol=500 * tol)
            assert diff[tol] <= 500 * tol * np.abs(v0).max()
        assert diff[1e-8] <= 0.02 * diff[1e-6]
        return
    # with friction, what a frame stores: the walls' forces averaged over average_steps steps
    forces = {}
    for order in ("forward", "backward", "shuffled"):
        cfg = small_config(**{**CD_SMALL, "cd": {**CD_SMALL["cd"], "sweep_order": order}})
        t = BiaxialTest(cfg)
        try:
            t.restore(run.grains(), run.attrs["reference"], run.state(2))
            t.sys.set_condition("free")
            t.sys.advance(cfg.cd.average_steps)
            forces[order] = t.sys.wall_state().force
        finally:
            t.release()
    for order in ("backward", "shuffled"):
        np.testing.assert_allclose(forces[order], forces["forward"], rtol=0.03)


def test_active_set_sweeps_give_the_full_sweeps_solution(cd_store):
    """The sweeps between two full ones visit only the contacts carrying an impulse
    (gkin.engines.cd.nlgs): frictionless, one step so solved (a full sweep every 10) and one
    where every sweep is full give the same velocities, to what the tolerance leaves (the bound
    the sweep orders are held to above), and the same walls' forces."""
    path, rid = cd_store
    run = gkin.open(path).run(rid)
    tol = 1e-6
    v_full, f_full = _one_step(run, 2, "forward", tol, 0.0, check_every=1)
    v_act, f_act = _one_step(run, 2, "forward", tol, 0.0, check_every=10)
    assert np.abs(v_act - v_full).max() <= 500 * tol * np.abs(v_full).max()
    np.testing.assert_allclose(f_act, f_full, rtol=500 * tol)
