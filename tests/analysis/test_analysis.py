"""Analysis built-ins against closed forms, the plugin contract, and evaluation on a real store."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import Delaunay

import gkin
from gkin import testing
from gkin.analysis import (
    bagi,
    best_fit,
    centres,
    contact_point,
    continuum_curves,
    delaunay_pairs,
    discrepancy,
    distance_pairs,
    isotropic,
    orientation_distribution,
    prediction_curves,
    radius_pairs,
)
from gkin.analysis import plugins as plugins_mod
from gkin.analysis.evaluate import evaluate_run, select
from gkin.analysis.increment import Increment
from gkin.analysis.items import LocalVariable, NeighbourDefinition, StrainEstimator
from gkin.analysis.variables import contact_point_linear, contact_point_rate

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def packing():
    return testing.random_packing(500, seed=3)


def _contacts_of(x, r):
    p = distance_pairs(x, r, 0.4)
    l = x[p[:, 1]] - x[p[:, 0]]
    return {"pair": p.astype(np.int32), "point": x[p[:, 0]] + 0.5 * l}


@pytest.mark.parametrize("with_rotation", [False, True])
def test_best_fit_recovers_any_affine_gradient_for_every_neighbour_definition(packing, with_rotation):
    x, r = packing
    A = np.array([[2e-3, -7e-4], [3e-4, -1.5e-3]])
    if with_rotation:
        A = A + np.array([[0.0, -0.02], [0.02, 0.0]])
    inc = testing.affine_increment(x, r, A, rotation=0.02 if with_rotation else 0.0, contacts=_contacts_of(x, r))
    regs = plugins_mod.registered(plugins_mod.manager(entry_points=False))
    nds = [g for g in regs if g.kind == "neighbours"]
    assert len(nds) >= 4
    for nd in nds:
        p = nd.item.find(inc)
        if nd.item.name == "shell" and len(p) == 0:  # between the jittered lattice's distances
            continue
        g = best_fit(inc.branches(p), centres(inc, p))
        assert np.abs(g - A).max() <= 1e-10 * np.abs(A).max(), nd.label


def test_isotropic_recovers_the_strain_on_an_isotropic_packing():
    x, r = testing.random_packing(1000, seed=5)
    S = np.array([[1e-3, 4e-4], [4e-4, -2e-3]])
    inc = testing.affine_increment(x, r, S)
    p = radius_pairs(x, r, 2.0)
    g = isotropic(inc.branches(p), centres(inc, p))
    # stated tolerance: 2 % of the largest component (fabric anisotropy of a finite random packing)
    assert np.abs(g - S).max() <= 0.02 * np.abs(S).max()
    assert np.allclose(g, g.T)


def test_bagi_is_exact_on_a_triangulated_domain(packing):
    x, r = packing
    A = np.array([[1e-3, 2e-3], [-5e-4, 4e-4]])
    inc = testing.affine_increment(x, r, A)
    assert np.abs(bagi(inc.position, inc.displacement) - A).max() <= 1e-12 * np.abs(A).max()


def test_contact_point_equals_centres_without_rotation(packing):
    x, r = packing
    inc = testing.affine_increment(x, r, np.array([[1e-3, 2e-4], [0, -1e-3]]), contacts=_contacts_of(x, r))
    p = inc.contact_pairs()
    np.testing.assert_allclose(contact_point(inc, p), centres(inc, p), rtol=0, atol=1e-18)


def test_contact_point_on_two_disks_by_hand():
    # n at the origin, m at (2R, 0); contact point C at (R, 0).
    R = 1e-3
    x = np.array([[0.0, 0.0], [2 * R, 0.0]])
    inc = Increment(
        run_id="hand",
        a=0,
        b=1,
        position=x,
        displacement=np.array([[1e-6, 0.0], [0.0, 3e-6]]),
        rotation=np.array([2e-3, -1e-3]),
        radius=np.array([R, R]),
        contacts={"pair": np.array([[0, 1]], np.int32), "point": np.array([[R, 0.0]])},
    )
    # eq. 1 as printed: δc = δu_m − δu_n + e₃ × (δω_m r_m − δω_n r_n), r_m = C − G_m = (−R, 0), r_n = (R, 0)
    # e₃ × (ω r) = ω (−r_y, r_x): m: −1e-3·(0, −R) = (0, +1e-3 R); n: 2e-3·(0, R) = (0, 2e-3 R)
    linear = np.array([-1e-6, 3e-6 + 1e-3 * R - 2e-3 * R])
    np.testing.assert_allclose(contact_point_linear(inc, np.array([[0, 1]]))[0], linear, rtol=1e-12)
    # exact: (R(θ) − I) r: m: θ = −1e-3, r = (−R, 0) → (R(1 − cos 1e-3), R sin 1e-3);
    #                     n: θ = 2e-3,  r = (R, 0)  → (R(cos 2e-3 − 1), R sin 2e-3)
    exact = np.array(
        [-1e-6 + R * (1 - np.cos(1e-3)) - R * (np.cos(2e-3) - 1), 3e-6 + R * np.sin(1e-3) - R * np.sin(2e-3)]
    )
    np.testing.assert_allclose(contact_point(inc, np.array([[0, 1]]))[0], exact, rtol=1e-12)
    assert abs(exact[0] - linear[0]) > 1e-3 * abs(linear[0])  # the second-order term is there
    # swapping n and m flips the sign
    np.testing.assert_allclose(contact_point(inc, np.array([[1, 0]]))[0], -exact, rtol=1e-12)


@pytest.mark.parametrize("angle_deg", [1.0, 30.0, 120.0])
def test_contact_point_is_zero_for_a_rigid_rotation_of_the_whole_packing(packing, angle_deg):
    """Every grain turned by φ about the origin, as one rigid body: the contact point moves the
    same as a point of either grain, δc = 0 exactly, at any angle; the first-order form is wrong
    by about |r| φ²/2."""
    x, r = packing
    phi = np.radians(angle_deg)
    Rot = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
    inc = testing.affine_increment(x, r, Rot - np.eye(2), rotation=phi, contacts=_contacts_of(x, r))
    p = inc.contact_pairs()
    scale = r.mean() * phi
    assert np.abs(contact_point(inc, p)).max() < 1e-12 * scale
    err = np.abs(contact_point_linear(inc, p)).max()
    assert err > 0.2 * r.min() * phi**2


def test_two_point_contacts_are_one_contact_at_their_midpoint():
    R = 1e-3
    x = np.array([[0.0, 0.0], [2 * R, 0.0]])
    two = {"pair": np.array([[0, 1], [0, 1]], np.int32), "point": np.array([[R, 0.5 * R], [R, -0.3 * R]])}
    one = {"pair": np.array([[0, 1]], np.int32), "point": np.array([[R, 0.1 * R]])}
    kw = dict(
        run_id="hand",
        a=0,
        b=1,
        position=x,
        displacement=np.array([[1e-6, 0.0], [0.0, 3e-6]]),
        rotation=np.array([0.3, -0.2]),
        radius=np.array([R, R]),
    )
    got = contact_point(Increment(contacts=two, **kw), np.array([[0, 1]]))
    np.testing.assert_allclose(got, contact_point(Increment(contacts=one, **kw), np.array([[0, 1]])), rtol=1e-13)
    assert got.shape == (1, 2)


def test_contact_point_rate_is_the_velocity_field_times_the_duration():
    R = 1e-3
    x = np.array([[0.0, 0.0], [2 * R, 0.0]])
    v = np.array([[1e-3, 0.0], [0.0, 2e-3]])
    w = np.array([0.5, -0.25])
    inc = Increment(
        run_id="hand",
        a=0,
        b=1,
        position=x,
        displacement=np.zeros((2, 2)),
        rotation=np.zeros(2),
        radius=np.array([R, R]),
        contacts={"pair": np.array([[0, 1]], np.int32), "point": np.array([[R, 0.0]])},
        velocity=v,
        spin=w,
        duration=2e-3,
    )
    # v_m − v_n + e₃ × (ω_m r_m − ω_n r_n): r_m = (−R, 0): −0.25 (0, −R); r_n = (R, 0): 0.5 (0, R)
    expected = 2e-3 * np.array([-1e-3, 2e-3 + 0.25 * R - 0.5 * R])
    np.testing.assert_allclose(contact_point_rate(inc, np.array([[0, 1]]))[0], expected, rtol=1e-12)


def test_contact_point_refuses_pairs_that_are_not_contacts(packing):
    x, r = packing
    inc = testing.affine_increment(x, r, np.zeros((2, 2)), contacts=_contacts_of(x, r))
    with pytest.raises(ValueError, match="defined for contact pairs only"):
        contact_point(inc, radius_pairs(x, r, 2.3))


def _brute(x, cond):
    i, j = np.triu_indices(len(x), 1)
    d = np.linalg.norm(x[i] - x[j], axis=1)
    keep = cond(i, j, d)
    return {(a, b) for a, b in zip(i[keep].tolist(), j[keep].tolist())}


@pytest.mark.parametrize("seed", [0, 1])
def test_neighbour_pairs_against_brute_force(seed):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 0.05, size=(400, 2))
    r = rng.uniform(0.9e-3, 1.1e-3, size=400)
    got = {tuple(p) for p in distance_pairs(x, r, 0.2).tolist()}
    assert got == _brute(x, lambda i, j, d: d <= (r[i] + r[j]) * 1.2)
    got = {tuple(p) for p in radius_pairs(x, r, 2.3).tolist()}
    assert got == _brute(x, lambda i, j, d: d <= 2.3 * 2 * r.mean())
    tri = Delaunay(x)
    ref = set()
    for s in tri.simplices.tolist():
        for a, b in ((s[0], s[1]), (s[1], s[2]), (s[2], s[0])):
            ref.add((min(a, b), max(a, b)))
    assert {tuple(p) for p in delaunay_pairs(x).tolist()} == ref


def test_orientation_bins_of_pure_shear_are_the_analytic_curves():
    rng = np.random.default_rng(7)  # uniform random centres: every orientation is present
    x = rng.uniform(0, 0.06, size=(1500, 2))
    r = np.full(1500, 1e-3)
    g = 1e-3
    E = np.array([[0.0, g], [g, 0.0]])  # pure shear: n·E·n = g sin 2θ, t·E·n = g cos 2θ
    inc = testing.affine_increment(x, r, E)
    p = radius_pairs(x, r, 3.0)
    l = inc.branches(p)
    d = orientation_distribution(l, centres(inc, p), bins=36)
    th = np.radians(d["orientation_deg"])
    ok = d["count"] > 0
    assert ok.sum() == 36
    c = continuum_curves(E, 36)
    np.testing.assert_allclose(c["normal"], g * np.sin(2 * th), atol=1e-15)
    np.testing.assert_allclose(c["shear"], g * np.cos(2 * th), atol=1e-15)
    # each pair exactly on its curve; bins average over 5°, so within the bin's spread
    np.testing.assert_allclose(d["normal_mean"], g * np.sin(2 * th), atol=g * np.radians(5))
    # the discrepancy is taken from the eq. 9 prediction binned over the same pairs: 0 for an
    # affine field, to round-off; from the curves at the bin centres the pairs' spread of
    # orientation within each bin alone would leave a floor (measured 2.1e-3 here)
    assert discrepancy(d, prediction_curves(l, E, 36)) < 1e-12
    floor = discrepancy(d, c)
    assert 1e-3 < floor < 0.03
    # at 3600 bins the bins' spread is gone: the curves at the centres agree too
    A = np.array([[1e-3, 3e-4], [3e-4, -1e-3]])
    inc = testing.affine_increment(x, r, A)
    d = orientation_distribution(l, centres(inc, p), bins=3600)
    assert discrepancy(d, continuum_curves(A, 3600)) < 2e-3
    assert discrepancy(d, prediction_curves(l, A, 3600)) < 1e-12


def test_stored_discrepancy_of_an_affine_run_is_zero(tmp_path):
    """Every grain following the walls' strain (gkin.testing.synthetic_store, a diagonal field):
    each stored distribution of the centres is the eq. 9 prediction, so its discrepancy is 0 to
    round-off at every increment and for every neighbour definition (from the curves at the bin
    centres it was ~0.05 on this jittered lattice), and the figures' increment-averaged one too."""
    from gkin.outputs import figures

    A = np.diag([4e-4, -9e-4])
    path, rid = testing.synthetic_store(tmp_path / "affine.zarr", n_grains=100, A=A)
    evaluate_run(path, rid)
    run = gkin.open(path).run(rid)
    np.testing.assert_allclose(run.analysis("estimator/boundary")["gradient"][0], A, atol=1e-15)
    combos = [c for c in figures.distribution_entries(run) if c.endswith("/centres")]
    assert {"contact/centres", "radius(c=2.3)/centres", "delaunay/centres"} <= set(combos)
    for c in combos:
        d = run.analysis(f"distribution/{c}")
        some = d["pairs"] > 0  # (a shell between the lattice's distances holds no pair: NaN there)
        assert some.any() or c.startswith("shell"), c
        assert np.all(d["discrepancy"][some] < 1e-9) and np.all(np.isnan(d["discrepancy"][~some])), c
    by_nd = figures.discrepancy_by_neighbours(run)
    assert by_nd and np.nanmax(list(by_nd.values())) < 1e-9, by_nd


def test_references_the_walls_miss_the_shear_the_sample_follows(tmp_path):
    """An affine run with a shear component (walls on the packing's bounding box, so they see
    its diagonal only): ``boundary`` misses ε_xy; ``sample`` (the least-squares fit of every
    centre) and ``interior`` (the grains > 2 D_max from the walls) recover the full gradient to
    1e-12 (over the second increment A(I + A)⁻¹: the field is A x of the first frame); every
    centres distribution is 0 away from ``sample`` and ``interior``, not from the walls."""
    from gkin.analysis import continuum

    A = np.array([[4e-4, 3e-4], [3e-4, -9e-4]])
    path, rid = testing.synthetic_store(tmp_path / "shear.zarr", n_grains=300, A=A)
    evaluate_run(path, rid)
    run = gkin.open(path).run(rid)
    want = [A, A @ np.linalg.inv(np.eye(2) + A)]
    for ref in ("sample", "interior"):
        g = run.analysis(f"estimator/{ref}")["gradient"]
        for k in range(2):
            np.testing.assert_allclose(g[k], want[k], rtol=0, atol=1e-12 * np.abs(A).max())
    b = run.analysis("estimator/boundary")["gradient"][0]
    assert b[0, 1] == 0 and b[1, 0] == 0 and abs(b[1, 1] - A[1, 1]) < 1e-12
    d = run.analysis("distribution/radius(c=2.3)/centres")
    assert continuum.references(d) == ["boundary", "sample", "interior"]
    assert d["discrepancy"].shape == (2, 3) and d["uniform_normal_mean"].shape == (2, 3, 36)
    assert np.all(d["discrepancy"][:, 1:] < 1e-9) and np.all(d["discrepancy"][:, 0] > 0.1)
    # the increment-averaged view the report reads: the sample's ε_xy/ε_a and its discrepancies
    ratio = continuum.shear_ratio(run, "sample")
    dea = continuum.increment_strain(run, run.analysis("estimator/sample"))
    np.testing.assert_allclose(ratio * dea, [w[0, 1] for w in want], rtol=1e-9)
    for kind in ("radius", "shell"):
        _, hi, dd = continuum.versus_distance(run, ("normal",), "sample", kind)
        assert len(hi) and np.nanmax(dd) < 1e-9
        _, hi, db = continuum.versus_distance(run, ("normal",), "boundary", kind)
        assert np.nanmin(db) > 0.05  # the walls' reference misses the shear's normal part
    _, hi, _ = continuum.versus_distance(run, ("normal",), "sample", "radius")
    assert hi.max() >= 6.0  # stored radii reach 6 D_m


def test_shells_are_the_differences_of_the_cumulative_radii(tmp_path):
    """shell(lo,hi) holds exactly the pairs of radius(hi) that are not in radius(lo): per
    increment and bin, its count is the difference of the two counts and its mean the
    difference of the sums over that count."""
    path, rid = testing.synthetic_store(tmp_path / "s.zarr", n_grains=200)
    evaluate_run(path, rid)
    run = gkin.open(path).run(rid)
    lo = run.analysis("distribution/radius(c=2.3)/centres")
    hi = run.analysis("distribution/radius(c=2.6)/centres")
    sh = run.analysis("distribution/shell(lo=2.3,hi=2.6)/centres")
    n_lo, n_hi = lo["local_count"], hi["local_count"]
    np.testing.assert_array_equal(sh["local_count"], n_hi - n_lo)
    ok = sh["local_count"] > 0
    s = np.nan_to_num(hi["local_normal_mean"]) * n_hi - np.nan_to_num(lo["local_normal_mean"]) * n_lo
    np.testing.assert_allclose(sh["local_normal_mean"][ok], (s[ok] / sh["local_count"][ok]), rtol=1e-9, atol=1e-15)


def test_shells_see_the_distance_a_cumulative_radius_mixes(packing):
    """A hand-made local field that is the continuum's (δl = A l) beyond 3 D_m and twice it
    nearer: every shell beyond 3 D_m has D = 0, every nearer one D = 1 (the error is the field
    itself), while the cumulative r ≤ 6 D_m mixes them — neither 0 nor 1: a cumulative curve
    hides where the field becomes affine."""
    from gkin.analysis.neighbours import shell_pairs

    x, r = packing
    A = np.array([[5e-4, 2e-4], [2e-4, -1e-3]])
    d_mean = 2 * r.mean()

    def D(p):
        l = x[p[:, 1]] - x[p[:, 0]]
        near = np.linalg.norm(l, axis=1) <= 3 * d_mean
        dl = (l @ A.T) * np.where(near, 2.0, 1.0)[:, None]
        return discrepancy(orientation_distribution(l, dl), prediction_curves(l, A), ("normal",))

    radii = (1.2, 2.0, 3.0, 4.0, 5.0, 6.0)
    shells = [D(shell_pairs(x, r, a, b)) for a, b in zip(radii[:-1], radii[1:])]
    np.testing.assert_allclose(shells[:2], 1.0, rtol=1e-9)
    np.testing.assert_allclose(shells[2:], 0.0, atol=1e-12)
    assert 0.1 < D(radius_pairs(x, r, 6.0)) < 0.9


def test_local_arrays_are_stored_whole(tmp_path):
    """estimator/local_array stores each triangle's grains, area, gradient and strain, per
    increment (triangle_offsets): an affine run's every triangle has the imposed gradient, and
    its stored area is that of its grains' triangle at the increment's first frame."""
    A = np.array([[4e-4, 1e-4], [-2e-4, -9e-4]])
    path, rid = testing.synthetic_store(tmp_path / "affine.zarr", n_grains=100, A=A)
    evaluate_run(path, rid)
    run = gkin.open(path).run(rid)
    e = run.analysis("estimator/local_array")
    off, tri = e["triangle_offsets"], e["triangle_grains"]
    assert off[0] == 0 and off[-1] == len(tri) == len(e["triangle_area"]) == len(e["triangle_gradient"])
    assert len(off) == run.n_frames and tri.shape[1] == 3 and tri.min() >= 0 and tri.max() < run.n_grains
    for k, a in enumerate(e["frames"][:, 0]):
        # (the field is A x of the first frame's positions: A itself over the first increment)
        G = A if k == 0 else e["gradient"][k]
        g = e["triangle_gradient"][off[k] : off[k + 1]]
        np.testing.assert_allclose(g, np.broadcast_to(G, g.shape), rtol=1e-8, atol=1e-14)
        np.testing.assert_allclose(e["triangle_strain"][off[k] : off[k + 1]], 0.5 * (g + g.transpose(0, 2, 1)))
        x = run.frame(int(a))["position"]
        t = tri[off[k] : off[k + 1]]
        e1, e2 = x[t[:, 1]] - x[t[:, 0]], x[t[:, 2]] - x[t[:, 0]]
        np.testing.assert_allclose(
            e["triangle_area"][off[k] : off[k + 1]], 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]), rtol=1e-12
        )


BUILTIN_ITEMS = [
    g
    for g in plugins_mod.registered(plugins_mod.manager(entry_points=False))
    if g.kind in ("neighbours", "variable", "estimator")
]


@pytest.mark.parametrize("g", BUILTIN_ITEMS, ids=[f"{g.kind}:{g.label}" for g in BUILTIN_ITEMS])
def test_builtins_pass_the_plugin_contract(g):
    testing.checks_for(g.item)(g.item)
    if g.kind == "estimator" and g.item.affine_error > 0:  # a declared error is a real one
        with pytest.raises(AssertionError, match="affine field"):
            testing.check_strain_estimator(g.item, tolerance=1e-10)


def test_contract_catches_a_wrong_estimator():
    from gkin.analysis.items import StrainEstimator

    bad = StrainEstimator("half", pairs=lambda l, dl: 0.5 * best_fit(l, dl))
    with pytest.raises(AssertionError, match="half"):
        testing.check_strain_estimator(bad)


def test_evaluate_on_a_stored_run_then_skip(small_store):
    path, rid = small_store
    rows = evaluate_run(path, rid)
    assert rows and all(r["status"] in ("complete", "skipped") for r in rows)
    run = gkin.open(path).run(rid)
    n_inc = run.n_frames - 1
    d = run.analysis("distribution/radius(c=2.3)/centres")
    assert d["local_normal_mean"].shape == (n_inc, 36) and d["discrepancy"].shape == (n_inc, 3)
    dc = run.analysis("distribution/contact/centres")
    # the paper's finding: contact pairs are much further from the continuum than r ≤ 2.3 D_m
    assert np.nanmean(dc["discrepancy"][:, 0]) > np.nanmean(d["discrepancy"][:, 0])
    b = run.analysis("estimator/boundary")["strain"]
    bf = run.analysis("estimate/radius(c=2.3)/centres/best_fit")["strain"]
    # 300 grains: each increment's fit scatters around the walls' strain (localisation); on
    # average over the test it is the walls' strain
    assert abs(bf[:, 1, 1].mean() - b[:, 1, 1].mean()) < 0.1 * abs(b[:, 1, 1].mean())
    assert np.all(np.abs(bf[:, 1, 1] - b[:, 1, 1]) < 0.3 * np.abs(b[:, 1, 1]))
    rot = run.analysis("run/rotation")
    assert rot["mean_abs_rotation_deg"][0] == 0 and rot["mean_abs_rotation_deg"][-1] > 0
    sl = run.analysis("run/sliding")["sliding_fraction_all"]
    assert np.all((sl >= 0) & (sl <= 1)) and sl[-1] > 0
    ch = run.analysis("run/contact_changes")
    assert ch["lost"].sum() > 0 and ch["created"].sum() > 0
    assert "contact_point" not in str(list(run.g["analysis/distribution"].group_keys()))  # keys are neighbours
    assert "distribution/radius(c=2.3)/contact_point" not in run.g["analysis"]
    again = evaluate_run(path, rid)
    assert all(r["status"] == "skipped" for r in again)


def test_phases_and_entries_are_timed_for_the_profile(small_store):
    """benchmarks/profile.py adds the phases a run records and its entries' own seconds: the
    parts must lie within the whole they are parts of."""
    path, rid = small_store
    rows = evaluate_run(path, rid)
    run = gkin.open(path).run(rid)
    t = run.attrs["timings"]
    assert 0 < t["frames_s"] < t["compress_s"]
    phases = [t[k] for k in ("isotropic_s", "equilibrium_s")]
    assert all(p > 0 for p in phases) and sum(phases) <= t["consolidate_s"] * (1 + 1e-9)
    timed = [r for r in rows if r["status"] == "complete"]
    entries = {e["path"] for e in run.entries() if e["status"] == "complete"}
    for e in entries:  # every complete entry says what its computation took, a computed one here
        g = run.g["analysis"][e]
        assert g.attrs["wall_s"] >= 0
    assert sum(r["wall_s"] for r in timed) <= t["wall_s"] * 50  # seconds, not milliseconds or ns
    assert run.g["analysis"].attrs["frames_read_s"] > 0


def test_increment_api_and_frames_out_of_range(small_store):
    from gkin.analysis import Increment
    from gkin.analysis.increment import IncrementError
    from gkin.store import StoreError

    path, rid = small_store
    run = gkin.open(path).run(rid)
    inc = Increment.from_run(run, 0, 2)
    np.testing.assert_array_equal(inc.displacement, run.frame(2)["position"] - run.frame(0)["position"])
    # one frame rule for every reader: negative counts from the end, as run.frame does
    last = Increment.from_run(run, 0, -1)
    assert last.b == run.n_frames - 1
    np.testing.assert_array_equal(last.displacement, run.frame(-1)["position"] - run.frame(0)["position"])
    with pytest.raises(StoreError, match="frame b = 999"):
        Increment.from_run(run, 0, 999)
    with pytest.raises(StoreError, match=r"frame = 999 of run .*: must be in \[0, "):
        run.frame(999)
    with pytest.raises(IncrementError, match="need a < b"):
        Increment.from_run(run, 2, 1)


def test_selection_errors():
    regs = plugins_mod.registered(plugins_mod.manager(entry_points=False))
    with pytest.raises(plugins_mod.PluginError, match="plugin = 'nosuch'"):
        select(regs, ["nosuch"])
    with pytest.raises(plugins_mod.PluginError, match="defined on contact pairs only"):
        select(regs, ["contact_point", "radius(c=2.3)"])


PLUGIN = """
import numpy as np
from gkin.analysis import hookimpl, RunAnalysis, StrainEstimator, best_fit

@hookimpl
def gkin_strain_estimators():
    return [StrainEstimator("doubled_fit", pairs=lambda l, dl: 2 * best_fit(l, dl), doc="test")]

@hookimpl
def gkin_run_analyses():
    def boom(run):
        raise RuntimeError("this plugin fails on purpose")
    return [RunAnalysis("exploding", boom)]
"""


@pytest.mark.slow
def test_plugin_module_by_name_is_listed_and_evaluated(small_store, tmp_path):
    import shutil

    src, rid = small_store
    store = tmp_path / "copy.zarr"
    shutil.copytree(src, store)
    (tmp_path / "myplug.py").write_text(PLUGIN)
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}", "COLUMNS": "250"}
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "plugins", "--plugin", "myplug"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
    )
    assert r.returncode == 0 and "doubled_fit" in r.stdout and "exploding" in r.stdout
    evaluate_run(str(store), rid)  # the built-ins first
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "analyze", str(store), "--plugin", "myplug"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
    )
    assert r.returncode == 1, r.stdout + r.stderr  # one entry failed: reported, not fatal to the store
    assert "exploding" in r.stdout and "fails on purpose" in r.stdout
    run = gkin.open(store).run(rid)
    ent = run.g["analysis/run/exploding"]
    assert ent.attrs["status"] == "failed" and "fails on purpose" in ent.attrs["error"]
    new = run.analysis("estimate/radius(c=2.3)/centres/doubled_fit")
    ref = run.analysis("estimate/radius(c=2.3)/centres/best_fit")
    np.testing.assert_allclose(new["gradient"], 2 * ref["gradient"])
    assert new["attrs"]["signature"]["estimator:doubled_fit"]["plugin"] == "myplug"
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "analyze", str(store), "--plugin", "nosuchmodule"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
    )
    assert r.returncode == 2 and "nosuchmodule" in r.stderr
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "analyze", str(store), "--only", "nosuch"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
    )
    assert r.returncode == 2 and "plugin = 'nosuch'" in r.stderr


def test_hooks_are_called_through_pluggy_and_traced(monkeypatch, capsys):
    """GKIN_TRACE_PLUGINS=1: the hookcall monitor sees every hook call and what it returned."""
    monkeypatch.setenv("GKIN_TRACE_PLUGINS", "1")
    regs = plugins_mod.registered(plugins_mod.manager())
    err = capsys.readouterr().err
    for hook, _ in plugins_mod.HOOKS:
        assert f"gkin plugins: {hook}(gkin_version=" in err
    assert "gkin plugins: gkin_neighbour_definitions returned" in err
    assert "gkin.analysis.neighbours" in err
    # every registered item was announced by the tracer
    for r in regs:
        assert r.label in err
    # entry points are off in gkin's own tests: only built-in plugins registered
    assert {r.plugin for r in regs} <= set(plugins_mod.BUILTIN_MODULES)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: StrainEstimator("e"), "give exactly one of pairs= or frame= (got neither)"),
        (lambda: StrainEstimator("e", pairs=lambda l, dl: l, frame=lambda inc: inc), "(got both)"),
        (lambda: StrainEstimator("e", pairs=lambda l, dl: l, per_grain=lambda inc: inc), "per_grain= / per_triangle="),
        (lambda: LocalVariable("", lambda inc, p: p), "name = '': must be a non-empty string"),
        (lambda: LocalVariable("v", 3.0), "compute = 3.0 is not callable"),
        (lambda: NeighbourDefinition("n", lambda inc: None, params=[1]), "params = [1] must be a dict"),
    ],
    ids=["estimator-neither", "estimator-both", "per-grain-on-pairs", "empty-name", "not-callable", "params-list"],
)
def test_item_contracts_are_enforced_when_made(make, message):
    from gkin.analysis.items import ItemError

    with pytest.raises(ItemError, match=re.escape(message)):
        make()


def test_a_plugin_whose_item_breaks_its_contract_is_named(tmp_path, monkeypatch):
    mod = tmp_path / "bad_items_plugin.py"
    mod.write_text(
        "import gkin.analysis as ga\n\n@ga.hookimpl\ndef gkin_strain_estimators():\n"
        "    return [ga.StrainEstimator('nothing')]\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(
        plugins_mod.PluginError,
        match=r"gkin_strain_estimators of bad_items_plugin: raised "
        r"ItemError: strain estimator 'nothing': give exactly one",
    ):
        plugins_mod.registered(plugins_mod.manager(["bad_items_plugin"]))
