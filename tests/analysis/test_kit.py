"""The conformance kit fails wrong physics: each planted bug, in a throw-away item, is caught;
the correct item passes. (The built-ins pass it too: tests/analysis/test_analysis.py.)"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import Delaunay

from gkin import testing
from gkin.analysis import best_fit, canonical_pairs, contact_point, cross_e3, rotate_minus_identity
from gkin.analysis.items import LocalVariable, NeighbourDefinition, StrainEstimator
from gkin.analysis.variables import _contact_arms

# --------------------------------------------------------------------------- estimators
ESTIMATOR_BUGS = {
    "negated": lambda l, dl: -best_fit(l, dl),
    "transposed": lambda l, dl: best_fit(l, dl).T,
    "halved": lambda l, dl: 0.5 * best_fit(l, dl),
    "skew sign": lambda l, dl: (lambda g: 0.5 * (g + g.T) - 0.5 * (g - g.T))(best_fit(l, dl)),
    "order-dependent": lambda l, dl: best_fit(l, dl) * (1 + 1e-3 * np.sign(l[0, 0])),
}


@pytest.mark.parametrize("bug", list(ESTIMATOR_BUGS), ids=list(ESTIMATOR_BUGS))
def test_planted_estimator_bugs_are_caught(bug):
    with pytest.raises(AssertionError):
        testing.check_strain_estimator(StrainEstimator(f"bad-{bug}", pairs=ESTIMATOR_BUGS[bug]))


def test_field_outputs_of_the_wrong_shape_are_caught():
    from gkin.analysis.estimators import boundary

    ok = StrainEstimator("walls+field", frame=boundary, diagonal_only=True, per_grain=lambda inc: np.zeros(inc.n))
    testing.check_strain_estimator(ok)
    for bad in (lambda inc: np.zeros(inc.n - 1), lambda inc: None, lambda inc: np.full(inc.n, np.nan)):
        with pytest.raises(AssertionError, match="per_grain"):
            testing.check_strain_estimator(
                StrainEstimator("bad-field", frame=boundary, diagonal_only=True, per_grain=bad)
            )


def test_an_undeclared_inexact_estimator_fails_and_passes_when_declared():
    from gkin.analysis.estimators import isotropic

    with pytest.raises(AssertionError, match="affine field"):
        testing.check_strain_estimator(StrainEstimator("iso", pairs=isotropic))
    # inexact, and a strain (symmetric) by construction: both declared
    testing.check_strain_estimator(StrainEstimator("iso", pairs=isotropic, affine_error=0.1, symmetric=True))


def _weighted(w):
    """A weighted best fit: δa minimising Σ w(l) |δa l − δl|²."""

    def fit(l, dl):
        wk = w(l)
        return np.einsum("k,ki,kj->ij", wk, dl, l) @ np.linalg.inv(np.einsum("k,ki,kj->ij", wk, l, l))

    return fit


INVERSE_SQUARE = lambda l: 1.0 / np.einsum("ki,ki->k", l, l)  # noqa: E731
# bugs that every check on affine fields misses (any weighted least-squares fit is exact there)
OFF_AFFINE_BUGS = {
    "weights |l|² for 1/|l|²": _weighted(lambda l: np.einsum("ki,ki->k", l, l)),
    "weights ignored": best_fit,
    "symmetric part only": lambda l, dl: (lambda g: 0.5 * (g + g.T))(_weighted(INVERSE_SQUARE)(l, dl)),
}


def test_a_weighted_fit_declared_with_its_weights_passes():
    testing.check_strain_estimator(
        StrainEstimator("inverse-square", pairs=_weighted(INVERSE_SQUARE), weights=INVERSE_SQUARE)
    )


@pytest.mark.parametrize("bug", list(OFF_AFFINE_BUGS), ids=list(OFF_AFFINE_BUGS))
def test_bugs_off_the_affine_path_are_caught(bug):
    est = StrainEstimator("inverse-square", pairs=OFF_AFFINE_BUGS[bug], weights=INVERSE_SQUARE)
    with pytest.raises(AssertionError):
        testing.check_strain_estimator(est)


def test_every_failing_check_is_reported_not_only_the_first():
    with pytest.raises(AssertionError) as e:
        testing.check_strain_estimator(StrainEstimator("bad", pairs=lambda l, dl: -best_fit(l, dl)))
    text = str(e.value)
    assert "checks failed" in text and text.count("\n- [") >= 3, text  # every affine case and the rigid motion


def test_an_estimator_with_nothing_to_check_it_against_off_the_affine_path_is_warned_about():
    with pytest.warns(UserWarning, match="declares no weights="):
        testing.check_strain_estimator(StrainEstimator("plain", pairs=best_fit))


# --------------------------------------------------------------------------- local variables
def _eq1(moved_m, moved_n, sign=1.0):
    """A contact-point variable built from the parts of eq. 1, each term replaceable."""

    def compute(inc, pairs):
        pairs, r_m, r_n = _contact_arms(inc, pairs, "planted")
        n, m = pairs[:, 0], pairs[:, 1]
        u, w = inc.displacement, inc.rotation
        return sign * (u[m] - u[n] + moved_m(w, m, n, r_m, r_n) - moved_n(w, m, n, r_m, r_n))

    return compute


EXACT_M = lambda w, m, n, r_m, r_n: rotate_minus_identity(w[m], r_m)  # noqa: E731
EXACT_N = lambda w, m, n, r_m, r_n: rotate_minus_identity(w[n], r_n)  # noqa: E731
VARIABLE_BUGS = {
    "negated": _eq1(EXACT_M, EXACT_N, sign=-1.0),
    "rotation sign": _eq1(
        lambda w, m, n, r_m, r_n: rotate_minus_identity(-w[m], r_m),
        lambda w, m, n, r_m, r_n: rotate_minus_identity(-w[n], r_n),
    ),
    "rotation missing": _eq1(lambda *a: 0.0, lambda *a: 0.0),
    "R_m for n's arm": _eq1(EXACT_M, lambda w, m, n, r_m, r_n: rotate_minus_identity(w[n], r_m)),
    "θ_m for n's turn": _eq1(EXACT_M, lambda w, m, n, r_m, r_n: rotate_minus_identity(w[m], r_n)),
    "first order declared exact": _eq1(
        lambda w, m, n, r_m, r_n: cross_e3(w[m], r_m), lambda w, m, n, r_m, r_n: cross_e3(w[n], r_n)
    ),
}


def test_the_correct_contact_point_variable_passes():
    testing.check_local_variable(
        LocalVariable("planted-correct", _eq1(EXACT_M, EXACT_N), contacts_only=True, rotations="contact_point")
    )


@pytest.mark.parametrize("bug", list(VARIABLE_BUGS), ids=list(VARIABLE_BUGS))
def test_planted_local_variable_bugs_are_caught(bug):
    var = LocalVariable(f"bad-{bug}", VARIABLE_BUGS[bug], contacts_only=True, rotations="contact_point")
    with pytest.raises(AssertionError):
        testing.check_local_variable(var)


def test_a_variable_that_declares_the_wrong_rotation_kind_is_caught():
    with pytest.raises(AssertionError, match="rotations = 'none'"):
        testing.check_local_variable(LocalVariable("undeclared", contact_point, contacts_only=True))


def _midpoint(sign=1.0, mean=0.5, angle=lambda t: t):
    """δu_m − δu_n − e₃ × (θ̄ l), θ̄ = (θ_m + θ_n)/2: eq. 1 at the branch's midpoint (first order);
    ``sign``, ``mean`` and ``angle`` replaceable to plant bugs."""

    def compute(inc, pairs):
        p = np.asarray(pairs)
        n, m = p[:, 0], p[:, 1]
        l = inc.position[m] - inc.position[n]
        theta = angle(mean * (inc.rotation[m] + inc.rotation[n]))
        return inc.displacement[m] - inc.displacement[n] - sign * cross_e3(theta, l)

    return compute


MIDPOINT = _midpoint()  # what the variable means, declared as its rotations= (a callable)
MIDPOINT_BUGS = {
    "sign": _midpoint(sign=-1.0),
    "a forgotten ½": _midpoint(mean=1.0),
    "degrees": _midpoint(angle=np.degrees),
}


def test_a_variable_declaring_its_own_rigid_motion_term_passes():
    testing.check_local_variable(LocalVariable("midpoint", MIDPOINT, rotations=MIDPOINT))


@pytest.mark.parametrize("bug", list(MIDPOINT_BUGS), ids=list(MIDPOINT_BUGS))
def test_planted_midpoint_bugs_are_caught(bug):
    with pytest.raises(AssertionError, match="rotations = the declared callable"):
        testing.check_local_variable(LocalVariable("midpoint", MIDPOINT_BUGS[bug], rotations=MIDPOINT))


# --------------------------------------------------------------------------- neighbour definitions
def gabriel_brute_force(x, r=None):
    """Pairs whose diametral circle holds no other centre (O(N²) per pair, N small)."""
    x = np.asarray(x)
    i, j = np.triu_indices(len(x), 1)
    mid = 0.5 * (x[i] + x[j])
    rad2 = 0.25 * np.sum((x[i] - x[j]) ** 2, axis=1)
    keep = np.ones(len(i), bool)
    for k in range(len(x)):
        inside = np.sum((x[k] - mid) ** 2, axis=1) < rad2 * (1 - 1e-12)
        inside &= (i != k) & (j != k)
        keep &= ~inside
    return np.column_stack([i[keep], j[keep]])


def _gabriel(positions, mode: str = "correct"):
    """Gabriel graph from the Delaunay triangulation: an edge stays if the vertex opposite it in
    each of its (one or two) triangles sees it at an acute angle."""
    x = np.asarray(positions)
    s = Delaunay(x).simplices
    edges, opposite = [], []
    for a, b, c in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        edges.append(np.sort(s[:, [a, b]], axis=1))
        opposite.append(s[:, c])
    e, o = np.concatenate(edges), np.concatenate(opposite)
    acute = np.einsum("ka,ka->k", x[e[:, 0]] - x[o], x[e[:, 1]] - x[o]) > 0
    key = e[:, 0] * len(x) + e[:, 1]
    uniq, inv = np.unique(key, return_inverse=True)
    if mode == "not applied":
        ok = np.ones(len(uniq), bool)
    elif mode == "one triangle of two":  # only the first triangle seen for each edge
        first = np.full(len(uniq), -1)
        first[inv[::-1]] = np.arange(len(inv))[::-1]
        ok = acute[first]
    else:
        ok = np.ones(len(uniq), bool)
        np.logical_and.at(ok, inv, acute)
        if mode == "inverted":
            ok = ~ok
    return canonical_pairs(np.column_stack([uniq[ok] // len(x), uniq[ok] % len(x)]))


def test_the_correct_gabriel_graph_passes():
    testing.check_neighbour_definition(
        NeighbourDefinition("gabriel", lambda inc: _gabriel(inc.position)), reference=gabriel_brute_force
    )


@pytest.mark.parametrize("mode", ["inverted", "not applied", "one triangle of two"])
def test_planted_neighbour_bugs_are_caught(mode):
    nd = NeighbourDefinition(f"gabriel-{mode}", lambda inc: _gabriel(inc.position, mode))
    with pytest.raises(AssertionError, match="differs from the reference"):
        testing.check_neighbour_definition(nd, reference=gabriel_brute_force)


def test_a_definition_in_absolute_lengths_fails_the_scale_check_unless_declared():
    from scipy.spatial import cKDTree

    absolute = NeighbourDefinition(
        "within-3mm", lambda inc: canonical_pairs(cKDTree(inc.position).query_pairs(3e-3, output_type="ndarray"))
    )
    with pytest.raises(AssertionError, match="scaled together"):
        testing.check_neighbour_definition(absolute)
    testing.check_neighbour_definition(absolute, scale_invariant=False)


def test_an_unsorted_or_order_dependent_definition_is_caught():
    from gkin.analysis.neighbours import delaunay_pairs

    with pytest.raises(AssertionError, match="n < m"):
        testing.check_neighbour_definition(
            NeighbourDefinition("flipped", lambda inc: delaunay_pairs(inc.position)[:, ::-1])
        )
    with pytest.raises(AssertionError, match="order of the grains"):
        testing.check_neighbour_definition(
            NeighbourDefinition(
                "first-half", lambda inc: (lambda p: p[p[:, 1] < inc.n // 2])(delaunay_pairs(inc.position))
            )
        )


def _k_nearest(positions, k: int) -> np.ndarray:
    """Pairs (n, m) with m among n's k nearest centres or n among m's (a KD-tree)."""
    from scipy.spatial import cKDTree

    x = np.asarray(positions)
    _, idx = cKDTree(x).query(x, k=k + 1)  # the first is the grain itself
    return canonical_pairs(np.column_stack([np.repeat(np.arange(len(x)), k), idx[:, 1:].ravel()]))


def k_nearest_brute_force(positions, radii, k: int) -> np.ndarray:
    """The same rule over the full distance matrix."""
    x = np.asarray(positions)
    d = np.linalg.norm(x[:, None] - x[None], axis=2)
    np.fill_diagonal(d, np.inf)
    near = np.argsort(d, axis=1)[:, :k]
    return canonical_pairs(np.column_stack([np.repeat(np.arange(len(x)), k), near.ravel()]))


def test_a_declared_reference_is_used_without_references_given():
    nd = NeighbourDefinition(
        "knn", lambda inc, k: _k_nearest(inc.position, k), params={"k": 6}, reference=k_nearest_brute_force
    )
    testing.check_neighbour_definition(nd)
    off_by_one = NeighbourDefinition(
        "knn", lambda inc, k: _k_nearest(inc.position, k - 1), params={"k": 6}, reference=k_nearest_brute_force
    )
    with pytest.raises(AssertionError, match="differs from the reference"):
        testing.check_neighbour_definition(off_by_one)  # no references= given: the declared one


def test_a_definition_with_no_reference_is_warned_about_in_one_line():
    nd = NeighbourDefinition("knn", lambda inc, k: _k_nearest(inc.position, k - 1), params={"k": 6})
    with pytest.warns(UserWarning, match=r"^knn: no reference= declared or given") as w:
        testing.check_neighbour_definition(nd)
    assert "\n" not in str(w[0].message)


# --------------------------------------------------------------------------- the one-liner
PLUGIN_ITEMS = [
    NeighbourDefinition("gabriel", lambda inc: _gabriel(inc.position)),
    LocalVariable("planted-correct", _eq1(EXACT_M, EXACT_N), contacts_only=True, rotations="contact_point"),
]


@testing.parametrize_with_checks(PLUGIN_ITEMS, references={"gabriel": gabriel_brute_force})
def test_parametrize_with_checks(item, check):
    check(item)


# --------------------------------------------------------------------------- a store without an engine
@pytest.mark.slow
def test_synthetic_store_is_analysed_end_to_end_in_seconds(tmp_path):
    """gkin.testing.synthetic_store: a valid store without an engine; `gkin analyze` computes every
    entry, the best fit of the first increment is the imposed gradient, entries are listed, and a
    wrong path names the nearest stored ones."""
    import subprocess
    import sys

    import gkin
    from gkin.store import StoreError

    A = np.array([[4e-4, 1e-4], [-2e-4, -9e-4]])
    path, rid = testing.synthetic_store(tmp_path / "syn.zarr", n_grains=100, A=A)
    r = subprocess.run([sys.executable, "-m", "gkin.cli", "verify", path], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    r = subprocess.run([sys.executable, "-m", "gkin.cli", "analyze", path], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    run = gkin.open(path).run(rid)
    rows = run.entries()
    assert rows and all(e["status"] == "complete" for e in rows)
    g = run.analysis("estimate/radius(c=2.3)/centres/best_fit")["gradient"][0]
    np.testing.assert_allclose(g, A, rtol=1e-9, atol=1e-15)
    with pytest.raises(
        StoreError,
        match=r"entry = 'estimate/radius\(c=2.3\)/centre/best_fit' of run .*: not stored; "
        r"nearest stored: estimate/radius\(c=2.3\)/centres/best_fit",
    ):
        run.analysis("estimate/radius(c=2.3)/centre/best_fit")
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "show", path, "--run", rid, "--entries"],
        capture_output=True,
        text=True,
        env={**__import__("os").environ, "COLUMNS": "200"},
    )
    assert r.returncode == 0 and "estimate/radius(c=2.3)/centres/best_fit" in r.stdout, r.stdout + r.stderr
    assert f"{len(rows)} analysis entries" in r.stdout


@pytest.mark.slow
@pytest.mark.parametrize("columns", [80, 160])
def test_show_fits_a_terminal(tmp_path, columns):
    """gkin show at 80 and 160 columns: every run id whole, no cell cut to '…', the sample's state
    of every main run; --params and --json for the rest."""
    import json
    import os
    import subprocess
    import sys

    path = tmp_path / "s.zarr"
    ids = [testing.synthetic_store(path, n_grains=60, n_frames=2, seed=s)[1] for s in range(5)]
    env = {**os.environ, "COLUMNS": str(columns)}
    r = subprocess.run([sys.executable, "-m", "gkin.cli", "show", str(path)], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert max(len(ln) for ln in lines) <= columns, max(lines, key=len)
    assert "…" not in r.stdout, r.stdout
    for rid in ids:
        assert any(rid in ln for ln in lines), rid
        assert any(f"seed={ids.index(rid)}" in ln for ln in lines if rid in ln)  # what tells it apart
    assert "φ" in r.stdout and "--params" in r.stdout
    state_header = [ln for ln in lines if ln.startswith("┃ ") and "synthetic00" in ln]
    assert all(any(rid in h for h in state_header) for rid in ids)  # every state column named whole
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "show", str(path), "--params"], capture_output=True, text=True, env=env
    )
    assert r.returncode == 0 and "parameters that vary" in r.stdout and "…" not in r.stdout
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "show", str(path), "--json"], capture_output=True, text=True, env=env
    )
    doc = json.loads(r.stdout)
    assert [x["run_id"] for x in doc["runs"]] == sorted(ids) or {x["run_id"] for x in doc["runs"]} == set(ids)
    assert all(x["kind"] == "main" and x["state_frame0"]["solid_fraction"] > 0 for x in doc["runs"])


def test_an_entry_is_a_few_files_and_reads_back_the_same(tmp_path):
    """Arrays of one shape, dtype and dimensions are packed into one stored array: an entry holds
    a few files, and run.analysis returns every array it promised, with its shape."""
    import pathlib

    import gkin
    from gkin.analysis.evaluate import evaluate_run

    path, rid = testing.synthetic_store(tmp_path / "s.zarr", n_grains=100, n_frames=3)
    evaluate_run(path, rid)
    run = gkin.open(path).run(rid)
    e = run.g["analysis/distribution/radius(c=2.3)/centres"]
    files = [
        f
        for f in pathlib.Path(path, "runs", rid, "analysis", "distribution", "radius(c=2.3)", "centres").rglob("*")
        if f.is_file()
    ]
    promised = dict(e.attrs["arrays"])
    assert len(promised) >= 8 and len(files) <= len(promised), (len(promised), len(files))  # was 2 per array + 1
    d = run.analysis("distribution/radius(c=2.3)/centres")
    assert {k: list(np.shape(d[k])) for k in promised} == promised
    assert all(r["status"] == "skipped" for r in evaluate_run(path, rid) if r["name"].startswith("distribution/"))


def test_report_leads_with_what_a_reader_wants_and_shows_a_movie(tmp_path):
    """The run table holds only what tells runs apart (the full parameters one click away, per
    run); --movie writes an animated GIF of every main run, one image per frame, in the page."""
    import re
    import subprocess
    import sys

    from PIL import Image

    path = tmp_path / "s.zarr"
    ids = [testing.synthetic_store(path, n_grains=60, n_frames=3, seed=s)[1] for s in range(2)]
    out = tmp_path / "report"
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "report", str(path), "--out", str(out), "--quiet", "--movie"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    index = (out / "index.html").read_text()
    head = re.search(r"<h2>Runs</h2><table><tr>(.*?)</tr>", index).group(1)
    assert head.count("<th>") == 10  # a fixed set of columns, not one per parameter
    for rid, seed in zip(ids, range(2)):
        assert f"seed={seed}" in index and "<details><summary>all</summary>" in index
        gif = out / f"movie_rotation_{rid}.gif"
        assert f"src='{gif.name}'" in index
        with Image.open(gif) as im:
            assert im.n_frames == 3
    assert index.index("Headline numbers") < index.index("<h2>Samples</h2>") < index.index("<h2>Runs</h2>")
