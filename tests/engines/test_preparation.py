"""Samples a granular physicist would sign: the random gas, isotropic preparation (walls or
radius growth) in both engines, density control, and the state of frame 0."""

from __future__ import annotations

import numpy as np
import pytest

import gkin
from gkin.analysis.state import frame_state
from gkin.core import config, geometry
from gkin.core.frame import GrainState
from gkin.engines.shared import grains as G
from gkin.engines.shared.biaxial import BiaxialTest
from gkin.engines.shared.walls import ISOTROPIC
from gkin.study import execute

# the Tab. I and Tab. II samples and loadings, with fewer grains
DEM = {"engine": "dem", "sample": {"n_grains": 600}, "preparation": {"friction": 0.0}}
CD = {
    "engine": "cd",
    "sample": {"n_grains": 600, "d_min": 1e-3, "d_max": 3e-3},
    "preparation": {"friction": 0.0, "strain_rate": 5.0},
    "cd": {"dt": 1e-4},
    "consolidation": {"stress": 1e4, "check_every": 500},
}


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


@pytest.mark.slow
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


@pytest.mark.slow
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
    # at rest (issue 30): no uniform drift, no free spins left from the preparation
    assert state["mean_velocity"] < cfg.consolidation.rest_velocity
    assert state["rms_spin"] < cfg.consolidation.rest_spin


class Drifting:
    """A stand-in engine for :func:`gkin.engines.shared.preparation.compact`: static from the first
    check (σ₀ on every wall, no unbalanced force), its grains in a uniform drift ``drift`` (m/s)
    and spinning at ``spin`` (rad/s), a momentum mode no force sees. ``zero_velocities`` stops
    them, unless ``stubborn`` (the motion comes back at every advance)."""

    def __init__(self, n=50, drift=(0.0, 0.0), spin=0.0, stubborn=False):
        self.n, self.stubborn = n, stubborn
        self.v0, self.w0 = np.asarray(drift, float), float(spin)
        self.v, self.w = np.tile(self.v0, (n, 1)), np.full(n, self.w0)
        self.zeroed = self.rests = 0
        self.scale = 1.0

    def __getattr__(self, name):  # the controls compaction sets: nothing to do here
        return lambda *a, **k: None

    def advance(self, nsteps, diagnostics=True):
        if self.stubborn:
            self.v, self.w = np.tile(self.v0, (self.n, 1)), np.full(self.n, self.w0)
        return {"unbalanced_ratio": 1e-6}

    def isotropic_reached(self, mean_err, unbalanced, cfg):
        return True

    def state(self):
        return GrainState(position=np.zeros((self.n, 2)), velocity=self.v, spin=self.w, rotation=np.zeros(self.n))

    def zero_velocities(self):
        self.zeroed += 1
        self.v, self.w = np.zeros((self.n, 2)), np.zeros(self.n)

    def begin_rest(self, cfg):
        self.rests += 1


@pytest.mark.parametrize(
    "drift,spin,resets",
    [((0.0, 0.0), 0.0, 0), ((3e-3, 0.0), 0.0, 1), ((0.0, 0.0), 10.0, 1), ((5e-5, 0.0), 0.0, 0), ((2e-4, 0.0), 0.0, 1)],
    ids=["at-rest", "drifting", "spinning", "drift-below-1%", "drift-above-1%"],
)
def test_preparation_ends_at_rest(drift, spin, resets):
    """A static sample that drifts as a whole (30 % of the loading speed 0.01 m/s) or spins
    (ω R = 1e-2 m/s) is not taken as prepared: its velocities are zeroed and it re-equilibrates
    until at rest (mean velocity < 1 %, rms spin·R < 5 % of the loading speed); one at rest, or
    drifting below 1 %, is taken as it is."""
    from gkin.engines.shared import preparation

    cfg = cfg_of(DEM)
    g = G.disks(np.full(50, 1e-3), 2650.0)
    sys = Drifting(drift=drift, spin=spin)
    info = preparation.compact(sys, cfg, lambda: np.full(4, cfg.consolidation.stress), g)
    assert sys.zeroed == resets == info["rest_resets"] and sys.rests == resets
    assert info["rest_velocity"] < 0.01 and info["rest_spin"] < 0.05


def test_a_sample_that_keeps_drifting_is_refused():
    from gkin.engines.shared import preparation

    cfg = cfg_of(DEM)
    g = G.disks(np.full(50, 1e-3), 2650.0)
    sys = Drifting(drift=(3e-3, 0.0), stubborn=True)
    with pytest.raises(preparation.ConsolidationError, match=r"rest_velocity = 0.01.*not at rest"):
        preparation.compact(sys, cfg, lambda: np.full(4, cfg.consolidation.stress), g)
    assert sys.zeroed == preparation.MAX_REST_RESETS


def true_area_strain(run) -> np.ndarray:
    """ln(A/A₀) of the box between the walls at every frame (extension positive)."""
    w = run.series("walls")
    a = (w[:, 1] - w[:, 0]) * (w[:, 3] - w[:, 2])
    return np.log(a / a[0])


@pytest.mark.slow
def test_dense_sample_dilates_and_loose_one_contracts(tmp_path):
    """The same 600 grains prepared frictionless (dense) or with μ = 0.5 (loose), then loaded
    to 4 % at I ≈ 8e-5: the dense one is denser; its area grows over the second half of the test
    and ends above A₀ (dilatancy), while the loose one's shrinks and ends below it (the loose one
    reaches its critical state near 4 %: its last 1 % is flat). Measured (samples at rest, issue
    30): φ 0.833 and 0.800; ln(A/A₀) at 4 %: +1.29 % and −0.75 %, over the second half +1.19 %
    and −0.29 %."""
    out = {}
    for label, mu in (("dense", 0.0), ("loose", 0.5)):
        cfg = cfg_of(
            DEM,
            preparation={"friction": mu},
            compression={"velocity": 0.0125, "axial_strain": 0.04, "frame_every": 0.005},
        )
        path = str(tmp_path / f"{label}.zarr")
        run = gkin.open(path).run(execute.run(cfg, path).run_id)
        f0 = run.frame(0)
        st = frame_state(f0, run.contacts(0), run.wall_contacts(0), run.grains(), run.params)
        ev = true_area_strain(run)
        half = len(ev) // 2
        out[label] = (st["solid_fraction"], ev[-1], ev[-1] - ev[half])
    print(out)
    (phi_d, end_d, half_d), (phi_l, end_l, half_l) = out["dense"], out["loose"]
    assert phi_d > phi_l + 0.01
    assert end_d > 0 > end_l and half_d > 0 > half_l
