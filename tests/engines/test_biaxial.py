"""The biaxial protocol on a few hundred grains: consolidation, servo, peak, determinism, branches."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import small_config
from helpers import check_love_weber_equals_walls, love_weber_from_store

import gkin
from gkin.study import execute


def test_consolidated_stresses_within_one_percent(small_store):
    path, rid = small_store
    run = gkin.open(path).run(rid)
    f0 = run.frame(0)
    sigma0 = run.params["consolidation"]["stress"]
    # every wall, not just the mean of a pair
    w = f0["wall_force"]
    width, height = f0["walls"][1] - f0["walls"][0], f0["walls"][3] - f0["walls"][2]
    per_wall = w / np.array([height, height, width, width])
    assert np.all(np.abs(per_wall / sigma0 - 1) <= 0.01)
    assert run.series("solver/unbalanced_ratio")[0] <= run.params["consolidation"]["equilibrium_ratio"]


def test_lateral_stress_held_and_deviator_peaks(small_store):
    path, rid = small_store
    run = gkin.open(path).run(rid)
    stress = run.series("stress")
    sigma3 = run.params["consolidation"]["stress"]
    lateral = -stress[:, 0, 0]
    assert np.all(np.abs(lateral / sigma3 - 1) < 0.02)
    q = -stress[:, 1, 1] - lateral  # σ1 − σ3, compressive positive
    k = int(np.argmax(q))
    assert 0 < k < len(q) - 1, f"no interior peak: q = {q}"
    assert q[k] > 0.3 * sigma3
    assert q[-1] < q[k]
    ea = run.series("axial_strain")
    assert ea[-1] == pytest.approx(run.params["compression"]["axial_strain"], abs=1e-3)
    assert np.all(np.diff(ea) > 0)


@pytest.mark.slow
def test_same_seed_same_result(small_store, tmp_path):
    path, rid = small_store
    res = execute.run(small_config(), str(tmp_path / "again.zarr"))
    assert res.run_id == rid
    a = gkin.open(path).run(rid)
    b = gkin.open(str(tmp_path / "again.zarr")).run(rid)
    assert a.n_frames == b.n_frames
    for k in (0, a.n_frames - 1):
        fa, fb = a.frame(k), b.frame(k)
        for name in fa:
            assert np.array_equal(fa[name], fb[name]), name


def test_branch_same_condition_is_bitwise_restart(small_store):
    path, rid = small_store
    k0 = 3
    cfg = execute.branch_config(path, rid, k0, "free", increment=0.01)
    res = execute.run(cfg, path)
    store = gkin.open(path)
    child, parent = store.run(res.run_id), store.run(rid)
    assert child.parent == {"run_id": rid, "frame": k0}
    assert child.n_frames == 3
    for k in range(child.n_frames):
        a, b = child.state(k), parent.state(k0 + k)
        for name in a:
            if name in ("contacts", "wall_contacts"):
                for c in a[name]:
                    assert np.array_equal(a[name][c], b[name][c]), (k, name, c)
            else:
                assert np.array_equal(a[name], b[name]), (k, name)


def test_branch_bonded_loses_no_contact_and_carries_tension(small_store):
    path, rid = small_store
    res = execute.run(execute.branch_config(path, rid, 2, "bonded", increment=0.02), path)
    child = gkin.open(path).run(res.run_id)
    initial = {tuple(p) for p in child.contacts(0)["pair"]}
    assert child.contacts(0)["bonded"].all()
    assert len(initial) > 300
    for k in range(1, child.n_frames):
        c = child.contacts(k)
        pairs = {tuple(p) for p in c["pair"][c["bonded"]]}
        assert initial <= pairs
        assert not c["sliding"][c["bonded"]].any()
    # lateral extension of the sample puts some bonds in tension
    assert (child.contacts(child.n_frames - 1)["fn"] < 0).sum() > 0


def test_stress_from_stored_contacts_is_the_wall_stress(small_store):
    """Anyone can recompute the stress from the stored contacts (walls included): it is the
    walls' stress within 1 % at every frame, and the protocol's own Love–Weber tensor."""
    path, rid = small_store
    run = gkin.open(path).run(rid)
    check_love_weber_equals_walls(run)
    for k in range(run.n_frames):  # moment equilibrium: symmetric (up to rotational inertia)
        love = love_weber_from_store(run, k)
        assert abs(love[0, 1] - love[1, 0]) < 0.01 * abs(love[1, 1])
