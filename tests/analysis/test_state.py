"""The sample's state (gkin.analysis.state) against closed forms, and on stored runs of both
engines: what every result is reported with."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import gkin
from gkin.analysis.evaluate import evaluate_run
from gkin.analysis.state import QUANTITIES, frame_state, hexatic_order, non_rattlers, wall_contact_grains
from gkin.core.mechanics import at_coulomb_limit

ROOT = Path(__file__).resolve().parents[2]
PARAMS = {"sample": {"d_min": 2e-3, "d_max": 2e-3, "density": 2000.0}}


def triangular_lattice(nx, ny, r):
    i, j = np.meshgrid(np.arange(nx), np.arange(ny))
    x = 2 * r * (i + 0.5 * (j % 2)) + r
    y = np.sqrt(3) * r * j + r
    return np.column_stack([x.ravel(), y.ravel()])


def frame_of(x, r, pairs, normals, walls, stress=-1e4, wall_velocity=(0, 0, 0, 0)):
    m = len(pairs)
    frame = {
        "position": x,
        "rotation": np.zeros(len(x)),
        "walls": np.asarray(walls, float),
        "stress": stress * np.eye(2),
        "wall_velocity": np.asarray(wall_velocity, float),
    }
    contacts = {
        "pair": np.asarray(pairs).reshape(-1, 2),
        "normal": np.asarray(normals).reshape(-1, 2),
        "fn": np.ones(m),
        "ft": np.zeros(m),
    }
    grains = {"radius": np.full(len(x), r), "shape": np.zeros(len(x), np.int8)}
    return frame, contacts, {"grain": np.zeros(0, np.int64), "wall": np.zeros(0, np.int64)}, grains


def test_a_triangular_crystal():
    """Touching equal disks on a triangular lattice: φ of the lattice (π/(2√3) in the bulk),
    Z = 6 in the bulk, hexatic order 1, contact normals isotropic (six-fold: a = 0), gaps 0."""
    r = 1e-3
    x = triangular_lattice(30, 30, r)
    from scipy.spatial import cKDTree

    pairs = cKDTree(x).query_pairs(2 * r * (1 + 1e-9), output_type="ndarray")
    d = x[pairs[:, 0]] - x[pairs[:, 1]]
    walls = (x[:, 0].min() - r, x[:, 0].max() + r, x[:, 1].min() - r, x[:, 1].max() + r)
    st = frame_state(*frame_of(x, r, pairs, d / np.linalg.norm(d, axis=1)[:, None], walls), PARAMS)
    assert st["hexatic_order"] > 0.95  # 1 in the bulk; the hull's grains see a few odd edges
    assert st["fabric_anisotropy"] < 0.02  # six-fold; the boundary rows only
    assert st["coordination"] == pytest.approx(6.0, rel=0.08)  # boundary grains have fewer
    assert st["solid_fraction"] == pytest.approx(np.pi / (2 * np.sqrt(3)), rel=0.05)
    assert abs(st["mean_gap"]) < 1e-9 and abs(st["worst_gap"]) < 1e-9


def test_anisotropy_direction_gaps_rattlers_and_inertial_number():
    """A row of touching disks along x (normals along x) with a 1 % overlap: a = 2, direction
    0°; one free disk is a rattler; the inertial number from the walls' speeds and stress."""
    r = 1e-3
    n = 10
    x = np.column_stack([np.arange(n) * 2 * r * 0.99, np.zeros(n)])
    x = np.vstack([x, [[0.0, 0.05]]])  # a disk touching nothing
    pairs = np.column_stack([np.arange(1, n), np.arange(0, n - 1)])
    normals = np.tile([1.0, 0.0], (n - 1, 1))  # from pair[:,1] to pair[:,0]: +x
    walls = (-r, x[n - 1, 0] + r, -0.1, 0.1)
    v = (0.0, 0.0, 0.0, -0.02)  # top wall down at 0.02 m/s
    fr, c, wc, g = frame_of(x, r, pairs, normals, walls, stress=-5e3, wall_velocity=v)
    wc = {"grain": np.array([0, n - 1]), "wall": np.array([0, 1])}  # the row's ends touch the lateral walls
    st = frame_state(fr, c, wc, g, PARAMS)
    assert st["fabric_anisotropy"] == pytest.approx(2.0) and st["fabric_direction_deg"] == pytest.approx(0.0)
    assert st["worst_gap"] == pytest.approx(-0.01, rel=1e-9) and st["mean_gap"] == pytest.approx(-0.01, rel=1e-9)
    assert st["rattler_fraction"] == pytest.approx(1 / (n + 1))
    assert st["coordination_no_rattlers"] == pytest.approx(2 * (n - 1) / n)
    rate = 0.02 / 0.2
    assert st["inertial_number"] == pytest.approx(rate * 2e-3 * np.sqrt(2000.0 / 5e3))


def test_rattlers_are_removed_repeatedly():
    # a chain 0–1–2 hanging off a well-connected grain 3 (four wall contacts): 0 has one contact,
    # then 1 has one left, then 2: all three go, 3 stays
    pairs = np.array([[0, 1], [1, 2], [2, 3]])
    keep = non_rattlers(pairs, np.array([3, 3, 3, 3]), 4)
    assert keep.tolist() == [False, False, False, True]


def test_a_polygon_edge_on_a_wall_is_one_contact():
    """Two rows of one (grain, wall) contact (a polygon's edge on the wall: two points) count
    once: grain 0 has one contact (grain 1) and goes; grain 1, lying edge-on on wall 2, is then
    left with that one wall contact and goes too; grain 2 touches two walls and stays. Counted
    per row, grain 1 kept two contacts and stayed."""
    wc = {"grain": np.array([1, 1, 2, 2]), "wall": np.array([2, 2, 0, 3])}
    assert wall_contact_grains(wc).tolist() == [1, 2, 2]
    pairs = np.array([[0, 1]])
    assert non_rattlers(pairs, wall_contact_grains(wc), 3).tolist() == [False, False, True]
    assert non_rattlers(pairs, wc["grain"], 3).tolist() == [False, True, True]


def test_hexatic_order_of_a_square_lattice_is_small():
    i, j = np.meshgrid(np.arange(20), np.arange(20))
    x = np.column_stack([i.ravel(), j.ravel()]) * 2e-3 + np.random.default_rng(0).normal(0, 1e-7, (400, 2))
    assert hexatic_order(x, np.full(400, 1e-3)) < 0.5


@pytest.mark.slow  # (its stores come by request.getfixturevalue: the conftest hook cannot see them)
@pytest.mark.parametrize("fixture", ["small_store", "cd_store"])
def test_state_of_stored_runs(fixture, request):
    """Both engines' stored runs: the ``run/state`` entry has every quantity for every frame, its
    frame 0 is the consolidated sample (H/W as configured within 2 %, σ₀), the stored inertial
    number is the loading's, below 1e-4 (quasi-static), and the stored ``sliding`` flags are the
    Coulomb limit recomputed from the stored forces."""
    path, rid = request.getfixturevalue(fixture)
    evaluate_run(path, rid, plugins=["state", "sliding"])
    run = gkin.open(path).run(rid)
    d = run.analysis("run/state")
    assert d["attrs"]["status"] == "complete"
    for q in QUANTITIES:
        assert d[q].shape == (run.n_frames,), q
    assert d["aspect_ratio"][0] == pytest.approx(run.params["sample"]["aspect_ratio"], rel=0.02)
    assert d["mean_stress"][0] == pytest.approx(run.params["consolidation"]["stress"], rel=0.01)
    loading = run.attrs["loading"]
    h0 = run.attrs["reference"]["height"]
    s = run.params["sample"]
    assert loading["axial_strain_rate"] == pytest.approx(run.params["compression"]["velocity"] / h0)
    sigma3 = run.params["compression"]["lateral_stress"] or run.params["consolidation"]["stress"]
    i_nominal = loading["axial_strain_rate"] * 0.5 * (s["d_min"] + s["d_max"]) * np.sqrt(s["density"] / sigma3)
    assert loading["inertial_number"] == pytest.approx(i_nominal)
    assert loading["inertial_number"] <= 1e-4
    # per frame, with the measured mean stress (σ₁ > σ₃ under load): at most the nominal one
    assert np.all(d["inertial_number"][1:] <= 1.01 * i_nominal)
    if run.params["engine"] == "cd":
        assert np.all(d["worst_gap"] >= -1e-3) and np.all(d["mean_gap"] >= -1e-4)
    mu = run.params["contact"]["friction"]
    cd = run.params["engine"] == "cd"
    n_limit = n_slipping = 0
    for k in range(run.n_frames):
        c = run.contacts(k)
        np.testing.assert_array_equal(c["sliding"], at_coulomb_limit(c["fn"], c["ft"], mu, c["bonded"]))
        n_limit += c["sliding"].sum()
        n_slipping += c["slipping"].sum()
    assert n_limit > 0
    sl = run.analysis("run/sliding")
    # one definition of Fig. 8's sliding for both engines, at the frame's step: the DEM's Coulomb
    # test on its stored (the step's) forces; contact dynamics' slipping flag (its stored forces
    # are window means, the Coulomb test on them is kept apart as at_limit)
    assert sl["at_limit"].sum() == n_limit
    assert sl["sliding"].sum() == (n_slipping if cd else n_limit)
    if cd:
        assert n_slipping > n_limit  # the window means reach the limit for few of the slipping contacts
    assert ("slipping" if cd else "Coulomb") in str(sl["definition"])
    from gkin.outputs import figures

    fig = figures.sliding_vs_orientation([run])
    a1, a2, a3 = fig.get_axes()[:3]
    np.testing.assert_allclose(a1.get_lines()[0].get_ydata(), sl["sliding"][1:].mean(axis=0))
    allc = sl["contacts"][1:].sum(axis=0)
    np.testing.assert_allclose(a3.get_lines()[0].get_ydata(), allc / allc.mean())  # the texture panel
    assert ("CD: slipping at the frame's last step" if cd else "DEM: |f_t| ≥ μ f_n") in a1.get_title()


def test_show_prints_the_state_at_frame_0(small_store):
    path, rid = small_store
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "show", path],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={"COLUMNS": "250", "PATH": ""},
    )
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert [ln for ln in lines if ln.split("│")[1:2] == [f" {rid} "]]  # the run's row, its id whole
    st = gkin.open(path).run(rid)
    from gkin.analysis.state import state_at

    phi = state_at(st, 0)["solid_fraction"]
    # the sample at frame 0: one row per quantity, one column per main run (this store has one)
    phi_row = next(ln for ln in lines if ln.startswith("│ φ "))
    assert phi_row.split("│")[2].strip() == f"{phi:.3f}"
    assert "H/W" in r.stdout and "worst/d" in r.stdout
