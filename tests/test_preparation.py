"""Samples a granular physicist would sign: the random gas, isotropic preparation (walls or
radius growth) in both engines, density control, and the state of frame 0."""

from __future__ import annotations

import numpy as np
import pytest

import gkin
from gkin import config, geometry, runs
from gkin.analysis.state import frame_state
from gkin.engines import grains as G
from gkin.engines.biaxial import BiaxialTest
from gkin.engines.walls import ISOTROPIC

# the Tab. I and Tab. II samples and loadings, with fewer grains
DEM = {"engine": "dem", "sample": {"n_grains": 600}, "preparation": {"friction": 0.0}}
CD = {"engine": "cd", "sample": {"n_grains": 600, "d_min": 1e-3, "d_max": 3e-3},
      "preparation": {"friction": 0.0, "strain_rate": 5.0},
      "cd": {"dt": 1e-4}, "consolidation": {"stress": 1e4, "check_every": 500}}


def cfg_of(base, **over):
    d = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
    for sec, vals in over.items():
        d.setdefault(sec, {}).update(vals)
    return config.from_dict(d)


@pytest.mark.parametrize("shape", ["disk", "polygon", "elongated"])
def test_random_gas_has_the_fraction_and_shape_asked_and_no_overlap(shape):
    rng = np.random.default_rng(5)
    d = G.uniform_diameters(800, 1e-3, 3e-3, rng)
    g = G.make_grains(shape, d, 2650.0, 1.0, rng)
    total = G.areas(g).sum()
    box = G.gas_box(total, 0.3, 2.0)
    pos = G.random_gas(g, box, rng, clearance=1e-6)
    assert box[1] / box[0] == pytest.approx(2.0) and total / (box[0] * box[1]) == pytest.approx(0.3)
    # every grain inside the box, no two closer than the clearance (true shapes)
    assert np.all(pos - g.radius[:, None] >= 0) and np.all(pos + g.radius[:, None] <= box)
    from scipy.spatial import cKDTree

    pairs = cKDTree(pos).query_pairs(2 * g.radius.max(), output_type="ndarray")
    gaps = geometry.pair_gaps(pairs, pos, np.zeros(g.n), g.radius, g.n_vertices, g.vertices)
    assert gaps.min() >= 1e-6
    if shape == "elongated":  # long axes drawn as a stratified sample of [0, π): no direction
        phi = geometry.long_axis_angles(g.vertices, g.n_vertices, np.zeros(g.n))
        assert abs(np.mean(np.exp(2j * phi))) < 0.05
    # no lattice: the centres' nearest-neighbour distances are spread, not a few spacings
    nn = cKDTree(pos).query(pos, k=2)[0][:, 1]
    assert np.std(nn) / np.mean(nn) > 0.2


def test_too_dense_a_gas_is_a_one_line_error():
    with pytest.raises(G.GasError, match="could not be placed"):
        rng = np.random.default_rng(1)
        g = G.make_grains("disk", G.uniform_diameters(500, 1e-3, 3e-3, rng), 2650.0, 1.0, rng)
        G.random_gas(g, G.gas_box(G.areas(g).sum(), 0.7, 2.0), rng, max_rounds=20)


@pytest.mark.parametrize("base", [DEM, CD], ids=["dem", "cd"])
def test_isotropic_walls_keep_the_box_shape(base):
    """The ISOTROPIC walls close at one strain rate: W and H shrink by the same factor."""
    t = BiaxialTest(cfg_of(base, sample={"n_grains": 200}))
    try:
        t.generate()
        w0 = t.sys.wall_positions()
        t.sys.set_compaction(5.0)
        for k in range(4):
            t.sys.set_wall(k, mode=ISOTROPIC, target=t.cfg.consolidation.stress)
        t.sys.advance(2000)
        w = t.sys.wall_positions()
    finally:
        t.release()
    W0, H0, W, H = w0[1] - w0[0], w0[3] - w0[2], w[1] - w[0], w[3] - w[2]
    assert W < 0.99 * W0  # they did close
    assert (H / W) / (H0 / W0) == pytest.approx(1.0, abs=1e-12)
    assert (w[0] + w[1]) / 2 == pytest.approx((w0[0] + w0[1]) / 2, abs=1e-12 * W0)  # about the centre


FRAME0 = [
    ("dem-disk-walls", DEM, {}),
    ("dem-disk-radius_growth", DEM, {"preparation": {"method": "radius_growth"}}),
    ("cd-disk-walls", CD, {}),
    ("cd-polygon-walls", CD, {"sample": {"shape": "polygon"}}),
    ("cd-polygon-radius_growth", CD, {"sample": {"shape": "polygon"}, "preparation": {"method": "radius_growth"}}),
    # the contact-normal anisotropy of 600 elongated grains is ±0.05 from one packing to the next
    # (measured 0.03–0.15 over five seeds: grains align in domains a few lengths wide), so 1200
    ("cd-elongated-walls", CD, {"sample": {"shape": "elongated", "n_grains": 1200}}),
]


@pytest.mark.parametrize("name,base,over", FRAME0, ids=[f[0] for f in FRAME0])
def test_frame_0_is_isotropic_and_rigid(name, base, over):
    """Frame 0 of a few hundred grains of each shape and method: H/W within 2 % of the
    configured 2, contact normals isotropic (a = 2|⟨e^{2iθ}⟩| < 0.1), elongated grains without a
    preferential direction (|⟨e^{2iφ}⟩| < 0.15), σ₀ on every wall, and rigid grains rigid
    (worst gap ≥ −1e-3 d, mean ≥ −1e-4 d)."""
    cfg = cfg_of(base, **over)
    t = BiaxialTest(cfg)
    try:
        t.prepare()
        fr = t.frame().as_dict()
        state = frame_state(fr, fr["contacts"], fr["wall_contacts"], t.grain_arrays(), cfg.physics_dict())
    finally:
        t.release()
    print(name, {k: round(v, 5) for k, v in state.items()})
    assert state["aspect_ratio"] == pytest.approx(cfg.sample.aspect_ratio, rel=0.02)
    assert state["fabric_anisotropy"] < 0.1
    if cfg.sample.shape == "elongated":
        assert state["long_axis_anisotropy"] < 0.15
    sig = -np.diag(fr["stress"])
    np.testing.assert_allclose(sig, cfg.consolidation.stress, rtol=cfg.consolidation.tolerance)
    assert state["solid_fraction"] > 0.8  # dense: frictionless preparation
    assert state["coordination_no_rattlers"] >= 3.0
    if cfg.engine == "cd":
        assert state["worst_gap"] >= -1e-3 and state["mean_gap"] >= -1e-4


def true_area_strain(run) -> np.ndarray:
    """ln(A/A₀) of the box between the walls at every frame (extension positive)."""
    w = run.series("walls")
    a = (w[:, 1] - w[:, 0]) * (w[:, 3] - w[:, 2])
    return np.log(a / a[0])


def test_dense_sample_dilates_and_loose_one_contracts(tmp_path):
    """The same 600 grains prepared frictionless (dense) or with μ = 0.5 (loose), then loaded
    to 4 % at I ≈ 8e-5: the dense one is denser, and over the last quarter of the test its area
    grows (dilatancy) while the loose one's shrinks. Measured: φ 0.829 and 0.803; ln(A/A₀) over
    the last 1 %: +0.21 % and −0.22 %."""
    out = {}
    for label, mu in (("dense", 0.0), ("loose", 0.5)):
        cfg = cfg_of(DEM, preparation={"friction": mu},
                     compression={"velocity": 0.0125, "axial_strain": 0.04, "frame_every": 0.005})
        path = str(tmp_path / f"{label}.zarr")
        run = gkin.open(path).run(runs.execute(cfg, path).run_id)
        f0 = run.frame(0)
        st = frame_state(f0, run.contacts(0), run.wall_contacts(0), run.grains(), run.params)
        ev = true_area_strain(run)
        q = len(ev) // 4
        out[label] = (st["solid_fraction"], ev[-1] - ev[-1 - q])
    print(out)
    (phi_d, dv_d), (phi_l, dv_l) = out["dense"], out["loose"]
    assert phi_d > phi_l + 0.01
    assert dv_d > 0 > dv_l
