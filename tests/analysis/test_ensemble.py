"""Replicas as an axis (issue 31): workflows' replicas, the store's ensembles, ensemble statistics
against numpy/scipy, the verdicts, bands in the figures, and what adding a replica recomputes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

import gkin
from gkin import testing
from gkin.analysis import ensemble as ens
from gkin.analysis.evaluate import evaluate_run
from gkin.analysis.verdicts import verdict
from gkin.outputs import figures


def test_t_interval_is_scipys():
    """Mean, s/√R and mean ∓ t₀.₉₇₅,R−1 s/√R per element over the replicas, NaN-aware; one value:
    no interval."""
    rng = np.random.default_rng(4)
    v = rng.normal(10.0, 2.0, size=(5, 3))
    v[2, 1] = np.nan
    st = ens.t_interval(v)
    for j in range(3):
        x = v[:, j][np.isfinite(v[:, j])]
        lo, hi = stats.t.interval(0.95, len(x) - 1, loc=x.mean(), scale=stats.sem(x))
        assert st["mean"][j] == pytest.approx(x.mean()) and st["sem"][j] == pytest.approx(stats.sem(x))
        assert st["lo"][j] == pytest.approx(lo) and st["hi"][j] == pytest.approx(hi)
    one = ens.t_interval(np.array([[3.0]]))
    assert one["mean"][0] == 3.0 and np.isnan(one["lo"][0]) and np.isnan(one["sem"][0])


def test_bootstrap_is_a_seeded_percentile_interval():
    """The (nearest-rank) percentile interval of a statistic over resamples of the replicas with replacement,
    the same with the same seed, against the resampling done by hand; undefined (NaN) in too
    many resamples: no interval."""
    v = np.array([[1.0], [2.0], [4.0], [8.0]])
    point, lo, hi = ens.bootstrap(v, lambda x: float(np.mean(x)), n=500, seed=7)
    rng = np.random.default_rng(7)
    draws = [np.mean(v[rng.integers(0, 4, 4)]) for _ in range(500)]
    assert point == pytest.approx(3.75)
    assert (lo, hi) == pytest.approx(tuple(np.quantile(draws, [0.025, 0.975], method="nearest")))
    assert ens.bootstrap(v, lambda x: float(np.mean(x)), n=500, seed=7) == (point, lo, hi)
    nan = ens.bootstrap(v, lambda x: np.nan if x.max() == 8.0 else 1.0, n=200)
    assert np.isnan(nan[1]) and np.isnan(nan[2])


@pytest.mark.parametrize(
    "interval,region,want",
    [
        ((2.0, 2.5), (1.9, 2.7), "reproduced"),
        ((3.0, 4.0), (1.9, 2.7), "contradicted"),
        ((1.0, 1.5), (1.9, 2.7), "contradicted"),
        ((2.5, 3.5), (1.9, 2.7), "not decided"),
        ((0.1, 0.3), (0.0, np.inf), "reproduced"),
        ((-0.3, 0.1), (0.0, np.inf), "not decided"),
        ((-0.3, -0.1), (0.0, np.inf), "contradicted"),
        ((np.nan, np.nan), (0.0, np.inf), "not decided"),
        ((4.0, np.inf), (2.0, 2.6), "contradicted"),
    ],
)
def test_verdicts_from_intervals_on_each_side_of_the_paper(interval, region, want):
    assert verdict(interval, region) == want


@pytest.fixture(scope="module")
def replicas(tmp_path_factory):
    """Three replicas (seeds 0, 1, 2) of one synthetic physics, analysed, ensembles evaluated."""
    path = tmp_path_factory.mktemp("ens") / "s.zarr"
    ids = [testing.synthetic_store(path, n_grains=80, n_frames=3, seed=s)[1] for s in range(3)]
    for rid in ids:
        evaluate_run(
            str(path),
            rid,
            plugins=["rotation", "volumetric", "sliding", "contact_changes", "radius", "centres", "contact"],
        )
    rows = ens.evaluate_ensembles(str(path))
    return str(path), ids, rows


def test_the_store_lists_replicas_as_one_ensemble_with_statistics(replicas):
    path, ids, rows = replicas
    (e,) = gkin.open(path).ensembles()
    assert sorted(r.id for r in e.members) == sorted(ids) and e.seeds == [0, 1, 2]
    assert {r["status"] for r in rows[e.key]} == {"complete"}
    s = e.analysis("summary")
    assert s["replicas"] == 3
    v = s["rotation_mean_abs_deg"][:, 0]  # every grain's mean |θ| at the last frame, per replica
    assert v.shape == (3,) and np.std(v) > 0
    lo, hi = stats.t.interval(0.95, 2, loc=v.mean(), scale=stats.sem(v))
    assert s["rotation_mean_abs_deg_mean"][0] == pytest.approx(v.mean())
    assert (s["rotation_mean_abs_deg_lo"][0], s["rotation_mean_abs_deg_hi"][0]) == pytest.approx((lo, hi))
    # every replica's stored run analysis, array by array (a plugin's would be too)
    r = e.analysis("run/rotation")
    each = np.stack([gkin.open(path).run(i).analysis("run/rotation")["mean_abs_rotation_deg"] for i in sorted(ids)])
    np.testing.assert_allclose(r["mean_abs_rotation_deg_mean"], each.mean(axis=0))
    np.testing.assert_allclose(
        r["mean_abs_rotation_deg_hi"] - r["mean_abs_rotation_deg_mean"],
        stats.t.ppf(0.975, 2) * each.std(axis=0, ddof=1) / np.sqrt(3),
    )
    b = e.analysis("bootstrap")
    assert b["follows_radius"].shape == (3, 3)


def test_figures_draw_a_band_from_three_replicas_and_say_one_realisation_below(replicas):
    """An ensemble of three: one curve, its mean, with a band (a filled PolyCollection); two
    runs of it: each its own curve and the title says there is no interval."""
    path, ids, _ = replicas
    runs = list(gkin.open(path).runs())
    ax = figures.mean_rotation(runs).get_axes()[0]
    assert len([ln for ln in ax.get_lines() if not ln.get_label().startswith("_")]) == 1
    assert len(ax.collections) == 1 and "3 replicas" in ax.get_lines()[0].get_label()
    np.testing.assert_allclose(
        ax.get_lines()[0].get_ydata(), gkin.open(path).ensembles()[0].analysis("summary")["mean_abs_rotation_deg_mean"]
    )
    ax = figures.mean_rotation(runs[:2]).get_axes()[0]
    assert len(ax.collections) == 0 and len(ax.get_lines()) == 2
    assert "one realisation per curve: no interval" in ax.get_title()
    # Fig. 4: the mean fraction per bin over the replicas (common bins) and its band
    ax = figures.rotation_histogram(runs).get_axes()[0]
    mean, band = ax.patches
    assert band.get_fill() and not mean.get_fill()
    rels = [np.degrees(r.series("rotation")[-1] - r.series("rotation")[0]) for r in runs]
    from gkin.analysis.statistics import rotation_edges

    edges = rotation_edges(np.concatenate(rels))
    want = np.mean([np.histogram(x, bins=edges)[0] / len(x) for x in rels], axis=0)
    np.testing.assert_allclose(mean.get_data()[0], want)


@pytest.mark.slow
def test_adding_a_replica_recomputes_the_ensemble_and_nothing_else(replicas, tmp_path):
    import shutil

    path, ids, _ = replicas
    store = tmp_path / "s.zarr"
    shutil.copytree(path, store)
    (e,) = gkin.open(store).ensembles()
    before = {
        rid: {
            p["path"]: dict(gkin.open(store).run(rid).g[f"analysis/{p['path']}"].attrs)
            for p in gkin.open(store).run(rid).entries()
        }
        for rid in ids
    }
    assert {r["status"] for r in ens.evaluate_ensembles(str(store))[e.key]} == {"skipped"}
    new = testing.synthetic_store(store, n_grains=80, n_frames=3, seed=3)[1]
    evaluate_run(
        str(store),
        new,
        plugins=["rotation", "volumetric", "sliding", "contact_changes", "radius", "centres", "contact"],
    )
    rows = ens.evaluate_ensembles(str(store))[e.key]
    assert {r["status"] for r in rows} == {"complete"}
    (e4,) = gkin.open(store).ensembles()
    assert e4.n == 4 and e4.analysis("summary")["replicas"] == 4
    for rid in ids:  # the members' own entries untouched
        run = gkin.open(store).run(rid)
        assert {p["path"]: dict(run.g[f"analysis/{p['path']}"].attrs) for p in run.entries()} == before[rid]


def test_the_report_opens_with_computed_verdicts_stored_as_data(replicas, tmp_path):
    """verdicts.json holds every claim's row (the estimate and interval recomputed from the
    ensemble's entries); index.html opens with them, then one line per ensemble."""
    import json

    from gkin.outputs import report

    path, ids, _ = replicas
    index = report.build(path, tmp_path / "rep", progress=False)
    data = json.loads((tmp_path / "rep" / "verdicts.json").read_text())
    rows = data["verdicts"]
    claims = {r["claim"] for r in rows}
    assert {"centres_follow_from_2.3", "contacts_do_not_follow_centres", "sliding_peak_30"} <= claims
    (e,) = gkin.open(path).ensembles()
    s = e.analysis("summary")
    row = next(r for r in rows if r["claim"] == "contacts_do_not_follow_centres")
    assert row["replicas"] == 3 and row["estimate"] == pytest.approx(float(s["discrepancy_contact_centres_mean"][0]))
    assert row["interval"] == pytest.approx(
        [float(s["discrepancy_contact_centres_lo"][0]), float(s["discrepancy_contact_centres_hi"][0])]
    )
    assert row["verdict"] == verdict(tuple(row["interval"]), tuple(row["paper_region"]))
    text = index.read_text()
    assert text.index("Verdicts on the paper's claims") < text.index("Headline numbers")
    assert "(3 replicas, 95 % band)" in text


def test_an_ensemble_of_runs_with_only_some_analyses(tmp_path):
    """Replicas analysed for sliding alone (no distribution entry): the ensemble's entries are
    made from what there is, none fails."""
    path = tmp_path / "s.zarr"
    ids = [testing.synthetic_store(path, n_grains=60, n_frames=3, seed=s)[1] for s in range(3)]
    for rid in ids:
        evaluate_run(str(path), rid, plugins=["sliding"])
    (rows,) = ens.evaluate_ensembles(str(path)).values()
    assert rows and {r["status"] for r in rows} == {"complete"}
    b = gkin.open(path).ensembles()[0].analysis("bootstrap")
    assert b["sliding_count_peaks"].shape == (2, 3) and "follows_radius" not in b
