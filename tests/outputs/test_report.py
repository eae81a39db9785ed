"""Figures and the report from a small store made in the test (structure, not pixels)."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import gkin
from gkin.analysis import continuum
from gkin.analysis.evaluate import evaluate_run
from gkin.core.frame import Frame
from gkin.outputs import figures
from gkin.study import execute

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def analysed(small_store, tmp_path_factory):
    src, rid = small_store
    path = str(tmp_path_factory.mktemp("rep") / "s.zarr")
    shutil.copytree(src, path)
    child = execute.run(execute.branch_config(path, rid, 4, "blocked", increment=0.01), path).run_id
    for r in (rid, child):
        evaluate_run(path, r)
    return path, rid, child


def _lines(ax):
    return [l for l in ax.get_lines() if l.get_label() and not l.get_label().startswith("_")]


def test_strain_vs_orientation(analysed):
    path, rid, _ = analysed
    run = gkin.open(path).run(rid)
    fig = figures.strain_vs_orientation(run)
    axes = fig.get_axes()
    assert len(axes) == 2
    local = [figures.COMBO_NAMES[c] for c in figures.DEFAULT_COMBOS]
    for ax in axes:
        labels = [l.get_label() for l in _lines(ax)]
        # eq. 1's rate form first, the exact form last, named as what it follows; then the
        # continuum of each reference, named, the sample's with its ε_xy/ε_a
        assert labels[:5] == local and labels[0] == "contact points, eq. 1 rate form"
        assert labels[4].startswith("material points that touched")
        assert labels[5] == "continuum: walls (boundary) (normal strains only)"
        assert labels[6].startswith("continuum: sample's affine fit, ε_xy/ε_a = ")
        assert ax.get_xlabel() == "branch orientation (°)"
        # each local curve its own style (the first-order normal curve of disks is the centres')
        styles = {(str(l.get_linestyle()), l.get_marker()) for l in _lines(ax)[:5]}
        assert len(styles) == 5
    assert "compressive" in axes[0].get_title() and "shear" in axes[1].get_title()
    # the continuum line is the boundary strain's n·ε·n per unit axial strain of each increment —
    # ΔH/H_a, the configuration the boundary's δa and the local δl/|l_a| refer to: −δa_yy exactly
    d = run.analysis("distribution/contact/contact_point")
    ea = run.series("axial_strain")
    dea = figures.increment_axial_strain(ea, d["frames"][:, 0], d["frames"][:, 1])
    b = run.analysis("estimator/boundary")
    np.testing.assert_allclose(dea, -b["gradient"][:, 1, 1], rtol=1e-9)
    np.testing.assert_allclose(dea, (ea[d["frames"][:, 1]] - ea[d["frames"][:, 0]]) / (1 - ea[d["frames"][:, 0]]))
    assert np.all(dea > 0)
    walls, sample = _lines(axes[0])[5], _lines(axes[0])[6]
    np.testing.assert_allclose(walls.get_ydata(), np.nanmean(d["continuum_normal"][:, 0] / dea[:, None], axis=0))
    np.testing.assert_allclose(sample.get_ydata(), np.nanmean(d["continuum_normal"][:, 1] / dea[:, None], axis=0))
    # the sample's fit is the estimator/sample entry's gradient; its ε_xy per increment in the label
    s = run.analysis("estimator/sample")
    ratio = s["strain"][:, 0, 1] / dea
    assert f"{np.nanmean(ratio):+.2f}" in sample.get_label()
    # compression along y: per unit ΔH/H the continuum's normal strain is −1 at 90° in every
    # increment, so at the 87.5° bin, averaged, −sin² 87.5° + cos² 87.5° × (lateral / axial) ≈ −0.99
    # (per unit Δε_a it drifted as 1/(1 − ε_a): −1.24 at 20 %)
    assert -1.0 < walls.get_ydata()[17] < -0.98
    polar = figures.strain_vs_orientation(run, polar=True)
    assert all(ax.name == "polar" for ax in polar.get_axes())


def test_rotation_sliding_changes_macro_discrepancy(analysed):
    path, rid, child = analysed
    st = gkin.open(path)
    main, br = st.run(rid), st.run(child)
    f = figures.mean_rotation([main, br])
    ax = f.get_axes()[0]
    assert len(_lines(ax)) == 2 and ax.get_ylabel() == "mean |rotation| (°)"
    assert _lines(ax)[0].get_ydata()[0] == 0
    f = figures.rotation_histogram([main], at_strain=0.2)
    assert len(f.get_axes()[0].patches) == 1  # one stairs per run
    f = figures.sliding_vs_orientation([main, br])  # Fig. 8: the count, the fraction, every contact
    a1, a2, a3 = f.get_axes()
    assert len(_lines(a1)) == 2 and a1.get_ylabel() == "sliding contacts per bin"
    assert a3.get_xlabel() == "contact orientation (°)" and a3.get_ylabel() == "all contacts / mean bin"
    d = main.analysis("run/sliding")
    np.testing.assert_allclose(_lines(a1)[0].get_ydata(), d["sliding"][1:].mean(axis=0))
    f = figures.contact_changes([main, br])
    assert len(f.get_axes()) == 2 and [a.get_title() for a in f.get_axes()] == [
        "contacts lost (grain pairs)",
        "contacts created (grain pairs)",
    ]
    # a rate: per contact present and per unit of the run's axial strain (runs of other spans compare)
    for run, line in zip((main, br), _lines(f.get_axes()[0])):
        c = run.analysis("run/contact_changes")
        ea = run.series("axial_strain")
        with np.errstate(invalid="ignore", divide="ignore"):
            want = c["lost"].sum(axis=0) / c["contacts"].mean(axis=0) / (ea[-1] - ea[0])
        np.testing.assert_allclose(line.get_ydata(), want)
        assert f"ε_a {max(ea[0], 0) + 0.0:.1%}–{ea[-1]:.1%}" in line.get_label() and "-0.0%" not in line.get_label()
    f = figures.macro_response([main, br])
    assert len(f.get_axes()) == 2 and all(len(_lines(a)) == 2 for a in f.get_axes())
    f = figures.discrepancy_vs_distance([main])
    axes = f.get_axes()  # (cumulative, shells) × (walls, sample, interior)
    assert len(axes) == 6 and [a.get_title() for a in axes[:3]] == [
        "reference: walls (boundary)",
        "reference: sample's affine fit",
        "reference: interior's affine fit",
    ]
    for j, ref in enumerate(("boundary", "sample", "interior")):
        line = _lines(axes[j])[0] if _lines(axes[j]) else axes[j].get_lines()[0]
        c, want = figures.radius_discrepancy(main, ("normal",), ref)
        assert list(line.get_xdata()) == list(c) and c[-1] == 6.0 and len(c) == 9
        np.testing.assert_allclose(line.get_ydata(), want)
        shells = axes[3 + j].get_lines()[0]  # the shells' points, at their mid-radius
        lo, hi, ds = continuum.versus_distance(main, ("normal",), ref, "shell")
        np.testing.assert_allclose(shells.get_xdata(), 0.5 * (lo + hi))
        np.testing.assert_allclose(shells.get_ydata(), ds)
    assert axes[0].get_ylabel() == "D, cumulative r ≤ c"


@pytest.mark.parametrize("color", ["rotation", "nonaffine"])
def test_snapshot(analysed, color):
    path, rid, _ = analysed
    run = gkin.open(path).run(rid)
    fig = figures.snapshot(run, -1, color)
    ax = fig.get_axes()[0]
    circles, chains = ax.collections[0], ax.collections[1]
    assert len(circles.get_offsets()) == run.n_grains
    assert len(chains.get_segments()) == len(run.contacts(run.n_frames - 1)["pair"])
    assert len(fig.get_axes()) == 2  # the colour bar
    with pytest.raises(ValueError, match="color = 'mass'"):
        figures.snapshot(run, -1, "mass")


@pytest.mark.slow
def test_report_writes_index_and_only_existing_files_and_lists_failures(analysed, tmp_path):
    path, rid, child = analysed
    store = tmp_path / "s.zarr"
    shutil.copytree(path, store)
    st = gkin.open(store)
    w = st.create_run("broken00", {"params": {"seed": 99}})
    w.fail("Traceback ...\nRuntimeError: this run failed on purpose")
    out = tmp_path / "report"
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "report", str(store), "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 0, r.stderr
    index = (out / "index.html").read_text()
    refs = re.findall(r"(?:src|href)='([^']+)'", index)
    assert len(refs) >= 20
    for ref in refs:
        assert (out / ref).is_file(), ref
    for stem in (
        "macro",
        "mean_rotation",
        "rotation_histogram",
        "sliding",
        "contact_changes",
        "discrepancy",
        f"strain_{rid}",
        f"strain_{child}",
    ):
        assert f"{stem}.png" in refs and f"{stem}.svg" in refs, stem
    # a snapshot's grains and chains as vectors would be megabytes: its PNG, linked to itself
    assert f"snapshot_rotation_{rid}.png" in refs and not (out / f"snapshot_rotation_{rid}.svg").exists()
    assert "broken00" in index and "failed on purpose" in index
    assert "mean |rotation|" in index
    # the dilatancy word is the sign of Δ ln(W·H) over the stated window, recomputed from the frames
    run = gkin.open(store).run(rid)
    vol = run.analysis("run/volumetric")
    eps = run.series("axial_strain")
    walls = run.series("walls")
    area = (walls[:, 1] - walls[:, 0]) * (walls[:, 3] - walls[:, 2])
    k0 = int(np.flatnonzero(eps >= vol["dilatancy_from_strain"] - 1e-12)[0])
    dilatant = np.log(area[-1] / area[k0]) > 0
    assert bool(vol["dilatant"]) == dilatant
    assert f"<b>{'dilatant' if dilatant else 'contractant'}</b>" in index
    assert re.search(r"r ≤ [0-9.]+ D<sub>m</sub>", index)


def test_to_xarray(small_store):
    pytest.importorskip("xarray")
    path, rid = small_store
    run = gkin.open(path).run(rid)
    ds = run.to_xarray()
    assert ds.sizes["frame"] == run.n_frames and ds.sizes["grain"] == run.n_grains
    np.testing.assert_array_equal(ds["position"].isel(frame=2).values, run.frame(2)["position"])
    assert "grain_radius" in ds.coords


def test_snapshot_draws_polygons_as_they_are(tmp_path):
    from helpers import random_frame

    from gkin.store import open_store

    rng = np.random.default_rng(0)
    st = open_store(tmp_path / "poly.zarr")
    w = st.create_run("poly", {"params": {}})
    n = 3
    sq = 1e-3 * np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], float)
    verts = np.zeros((n, 4, 2))
    verts[0], verts[1] = sq, 0.5 * sq
    w.begin(
        {
            "radius": np.array([1.4e-3, 0.7e-3, 1e-3]),
            "mass": np.ones(n),
            "inertia": np.ones(n),
            "shape": np.array([1, 1, 0], np.int8),
            "vertices": verts,
            "n_vertices": np.array([4, 4, 0]),
        },
        {"region": [0, 0, 1, 1]},
    )
    for k in range(2):
        f = random_frame(n, 0, k, rng)
        f["position"] = np.array([[0.0, 0.0], [3e-3, 0.0], [0.0, 3e-3]])
        f["rotation"] = np.array([np.pi / 4, 0.0, 0.0]) * k
        f["walls"] = np.array([-3e-3, 6e-3, -3e-3, 6e-3])
        w.write_frame(Frame.from_dict(f))
    w.complete()
    fig = figures.snapshot(gkin.open(tmp_path / "poly.zarr").run("poly"), -1, "rotation")
    paths = fig.get_axes()[0].collections[0].get_paths()
    assert len(paths) == 3
    first = paths[0].vertices[:4]
    # the square turned by 45°: a vertex on the x axis at √2 mm
    assert np.isclose(np.abs(first[:, 0]).max(), np.sqrt(2) * 1e-3) and np.isclose(
        np.abs(first[:, 1]).min(), 0, atol=1e-12
    )
    assert len(paths[2].vertices) >= 32  # the disk


def test_headline_says_when_the_discrepancy_has_no_plateau():
    """The smallest matching r/D_m is quoted only when the discrepancy stopped improving before
    the largest radius stored; otherwise the headline says it was still decreasing there."""
    from gkin.outputs.report import _distance_phrase

    plateau = {"best": 0.10, "best_c": 2.6, "largest_c": 3.0, "c": 2.0, "discrepancy": 0.108}
    text = _distance_phrase(plateau)
    assert "at best (r ≤ 2.6 D<sub>m</sub>)" in text and "from <b>r ≤ 2 D<sub>m</sub></b>" in text
    assert "plateau" not in text
    still = {"best": 0.13, "best_c": 3.0, "largest_c": 3.0, "c": 3.0, "discrepancy": 0.13}
    text = _distance_phrase(still)
    assert "the largest radius stored, still decreasing there (no plateau" in text and "within 10%" not in text
    near = {**still, "c": 2.6, "discrepancy": 0.14}
    assert "within 10% of it from r ≤ 2.6 D<sub>m</sub> (0.14)" in _distance_phrase(near)


def test_report_items_that_name_nothing_are_one_line(analysed, tmp_path):
    """--items with a name no plugin item of the store has (it silently left every plugin's
    section out): one line naming it and what the store has, exit 2, nothing written."""
    path, _, _ = analysed
    out = tmp_path / "rep"
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "report", path, "--out", str(out), "--items", "nosuchthing"],
        capture_output=True,
        text=True,
    )
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert "items = 'nosuchthing' (--items): not a plugin item or plugin name (known: " in lines[0]
    assert not out.exists()


def test_the_headline_says_whether_frame_0_is_at_rest(tmp_path):
    """The report's first line: every main run at rest at frame 0 (mean velocity < 1 %, rms
    spin·R < 5 % of the loading speed), or which is not — a uniform drift of half the loading
    speed planted in a stored frame 0 is named."""
    import zarr

    from gkin import testing
    from gkin.outputs.report import rest_lines

    path, rid = testing.synthetic_store(tmp_path / "s.zarr", n_grains=60, rotation=0.0)
    (line,) = rest_lines(list(gkin.open(path).runs()))
    assert "every main run (1) starts at rest" in line
    v = zarr.open_group(path, mode="a")[f"runs/{rid}/frames/velocity"]
    v0 = v[0]
    v[0] = v0 + np.array([0.5 * gkin.open(path).run(rid).params["compression"]["velocity"], 0.0])
    (line,) = rest_lines(list(gkin.open(path).runs()))
    assert "1 of 1 main runs do not start at rest" in line and "5.0e-01" in line
