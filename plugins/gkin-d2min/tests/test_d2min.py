"""The D²min plugin: the gkin estimator contract, closed forms, and evaluation by gkin analyze."""

from __future__ import annotations

import subprocess
import sys

import gkin_d2min
import numpy as np
import pytest

from gkin import testing


def test_contract():
    testing.check_strain_estimator(gkin_d2min.D2MIN)


def test_affine_field_has_zero_d2min_and_a_kink_does_not():
    x, r = testing.random_packing(400, seed=2)
    A = np.array([[1e-3, 5e-4], [0.0, -2e-3]])
    inc = testing.affine_increment(x, r, A)
    J, d2, count = gkin_d2min.local_fits(inc.position, inc.displacement, 2.5 * 2 * r.mean())
    ok = count >= 3
    assert ok.mean() > 0.95
    assert np.nanmax(d2) < 1e-24 * (2.5 * 2 * r.mean()) ** 2  # the residual's rounding alone
    np.testing.assert_allclose(J[ok], np.broadcast_to(np.eye(2) + A, J[ok].shape), atol=1e-12)
    # a localised slip (upper half moves right): non-affine near the slip line only
    u = np.where(x[:, 1:2] > np.median(x[:, 1]), [[1e-4, 0.0]], [[0.0, 0.0]])
    d2 = gkin_d2min.local_fits(x, u, 2.5 * 2 * r.mean())[1]
    near = np.abs(x[:, 1] - np.median(x[:, 1])) < 2 * r.mean()
    far = np.abs(x[:, 1] - np.median(x[:, 1])) > 4 * 2.5 * 2 * r.mean()
    assert np.nanmean(d2[near]) > 100 * (np.nanmean(d2[far]) + 1e-30)


def test_d2min_of_a_small_increment_is_the_least_squares_residual():
    """A 0.01 % strain with a non-affine part of 1e-10 m (a tenth of an ångström): D²min is each
    grain's least-squares residual (numpy's lstsq, grain by grain) to 1e-6; a sum of squares of
    positions minus its fit would be off by tens of per cent (measured 28 %)."""
    x, r = testing.random_packing(400, seed=3)
    A = np.array([[-1e-4, 2e-5], [2e-5, 5e-5]])
    u = x @ A.T + np.random.default_rng(1).normal(0.0, 1e-10, x.shape)
    cutoff = 2.5 * 2 * r.mean()
    J, d2, count = gkin_d2min.local_fits(x, u, cutoff)
    p = gkin_d2min._pairs(x, cutoff)
    for g in np.flatnonzero(np.isfinite(d2))[::20]:
        nb = np.concatenate([p[p[:, 0] == g, 1], p[p[:, 1] == g, 0]])
        d, du = x[nb] - x[g], u[nb] - u[g]
        G, res, *_ = np.linalg.lstsq(d, du, rcond=None)  # du ≈ d Gᵀ
        np.testing.assert_allclose(J[g], np.eye(2) + G.T, rtol=0, atol=1e-9)
        np.testing.assert_allclose(d2[g], res.sum(), rtol=1e-6)
        assert 1e-21 < d2[g] < 1e-17


def test_listed_by_gkin_plugins():
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "plugins"],
        capture_output=True,
        text=True,
        env={**__import__("os").environ, "COLUMNS": "250"},
    )
    assert r.returncode == 0 and "d2min(cutoff=2.5)" in r.stdout and "gkin-d2min" in r.stdout


@pytest.mark.slow
def test_gkin_analyze_evaluates_it_and_only_it(tmp_path):
    from gkin.analysis import plugins as plugins_mod
    from gkin.analysis.evaluate import evaluate_run
    from gkin.core import config
    from gkin.engines.shared import backend
    from gkin.study import execute

    backend.init("cpu", 1, "f64")
    cfg = config.from_dict(
        {
            "seed": 4,
            "sample": {"n_grains": 150},
            "consolidation": {"equilibrium_ratio": 5e-3},
            "compression": {"velocity": 0.05, "axial_strain": 0.01, "frame_every": 0.005},
        }
    )
    store = str(tmp_path / "s.zarr")
    rid = execute.run(cfg, store).run_id
    # the store is analysed without the plugin (entry points off) ...
    rows = evaluate_run(store, rid, pm=plugins_mod.manager(entry_points=False))
    assert rows and not any("d2min" in r["name"] for r in rows)
    import gkin

    before = {k: dict(v.attrs) for k, v in gkin.open(store).run(rid).g["analysis/estimator"].groups()}
    # ... then `gkin analyze` with the plugin installed computes its entry and nothing else
    r = subprocess.run([sys.executable, "-m", "gkin.cli", "analyze", store], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    rows = evaluate_run(store, rid)  # now everything is there: all skipped
    assert all(x["status"] == "skipped" for x in rows), [x for x in rows if x["status"] != "skipped"]
    run = gkin.open(store).run(rid)
    est = run.g["analysis/estimator"]
    after = {k: dict(v.attrs) for k, v in est.groups()}
    assert set(after) - set(before) == {"d2min(cutoff=2.5)"}
    assert all(after[k] == before[k] for k in before)
    d = run.analysis("estimator/d2min(cutoff=2.5)")
    assert d["per_grain"].shape == (run.n_frames - 1, run.n_grains)
    assert np.nanmax(d["per_grain"]) > 0
    bf = run.analysis("estimator/boundary")["strain"]
    assert np.all(np.abs(d["strain"][:, 1, 1] - bf[:, 1, 1]) < 0.3 * np.abs(bf[:, 1, 1]))
    # the report draws the plugin's per-grain field in a section of its own
    out = tmp_path / "report"
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "report", store, "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    index = (out / "index.html").read_text()
    assert "Plugin gkin-d2min" in index
    assert (out / f"plugin_gkin-d2min_estimator_d2min_cutoff_2.5_{rid}.png").is_file(), sorted(
        p.name for p in out.iterdir()
    )


def test_a_grain_with_collinear_neighbours_gets_nan_and_the_frame_survives():
    x, r = testing.random_packing(300, seed=4)
    d = 2 * r.mean()
    far = x.max(axis=0) + 20 * d
    line = far + np.column_stack([np.arange(5) * d, np.zeros(5)])  # five grains in a row, far away
    xs = np.concatenate([x, line])
    u = np.concatenate([x @ np.array([[1e-3, 0.0], [0.0, -1e-3]]).T, line * 1e-3])
    J, d2, count = gkin_d2min.local_fits(xs, u, 2.5 * d)
    assert np.any(count[-5:] >= 3)  # some of the row have ≥ 3 neighbours ...
    assert np.all(np.isnan(d2[-5:])) and np.all(np.isnan(J[-5:]))  # ... all collinear: no fit
    ok = count[:-5] >= 3
    assert np.all(np.isfinite(d2[:-5][ok])) and ok.mean() > 0.95
