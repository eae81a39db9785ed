"""Bad input: one-line errors naming key, value and what is allowed; exit 2; nothing written."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gkin.core import config
from gkin.core.config import ConfigError
from gkin.core.timestep import contact_stiffness, critical_time_step

ROOT = Path(__file__).resolve().parents[2]

BAD = [
    ("[sample]\nn_grainz = 10\n", r"n_grainz = 10 in \[sample\]: unknown key"),
    ("[contact]\nkn = 'stiff'\n", r"kn = 'stiff' in \[contact\]: must be a number"),
    ("[sample]\nn_grains = 2.5\n", r"n_grains = 2.5 in \[sample\]: must be an integer"),
    ("[contact]\nkn = -1e8\n", r"kn = -100000000.0 in \[contact\]: must be > 0"),
    ("[contact]\nfriction = -0.3\n", r"friction = -0.3 in \[contact\]: must be >= 0"),
    ("[sample]\nd_min = 3e-3\nd_max = 2e-3\n", r"d_min = 0.003 in \[sample\]: must be <= d_max"),
    ("[time]\ndt = 1e-4\n", r"dt = 0.0001 in \[time\]: must be <= 0.5 × the critical time step"),
    ("[sample]\nn_grains = 5000\nwidth = 0.05\n", r"n_grains = 5000 in \[sample\]: the grains fill up to 3.\d+ of"),
    ("[compression]\ncondition = 'glued'\n", r"condition = 'glued' in \[compression\]: must be one of"),
    ("[backend]\narch = 'tpu'\n", r"arch = 'tpu' in \[backend\]: must be one of"),
    ("engine = 'cd'\n[backend]\nthreads = 0\n", r"threads = 0 in \[backend\]: must be >= 1"),
    ("[sample]\nshape = 'elongated'\n", r"shape = 'elongated' in \[sample\]: engine 'dem' takes only 'disk'"),
    (
        "engine = 'cd'\n[sample]\nshape = 'polygon'\nmin_vertices = 9\n",
        r"min_vertices = 9 in \[sample\]: must be <= max_vertices = 8",
    ),
    ("engine = 'cd'\n[cd]\ntheta = 0.3\n", r"theta = 0.3 in \[cd\]: must be >= 0.5"),
    ("engine = 'cd'\n[cd]\nsweep_order = 'random'\n", r"sweep_order = 'random' in \[cd\]: must be one of"),
    ("[time]\nsafety = 0.8\n", r"safety = 0.8 in \[time\]: must be <= 0.5"),
    (
        "[preparation]\nmethod = 'pluviation'\n",
        r"method = 'pluviation' in \[preparation\]: must be one of 'walls', 'radius_growth'",
    ),
    ("[preparation]\ninitial_fraction = 0.6\n", r"initial_fraction = 0.6 in \[preparation\]: must be <= 0.4"),
    (
        "[preparation]\nmethod = 'radius_growth'\ninitial_fraction = 0.3\nbox_fraction = 0.2\n",
        r"initial_fraction = 0.3 in \[preparation\]: must be < box_fraction = 0.2",
    ),
    ("[preparation]\nfriction = -1\n", r"friction = -1.0 in \[preparation\]: must be >= 0"),
    ("engine = 'cd'\n[cd]\ngap_correction = 2\n", r"gap_correction = 2.0 in \[cd\]: must be <= 1"),
    ("engine = 'cd'\n[cd]\naverage_steps = 0\n", r"average_steps = 0 in \[cd\]: must be >= 1"),
]


@pytest.mark.parametrize("text,message", BAD)
def test_bad_config_in_python(text, message, tmp_path):
    p = tmp_path / "c.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=message):
        config.load(p)


@pytest.mark.parametrize("text,message", BAD[:4] + BAD[5:8])
def test_bad_config_on_the_command_line(text, message, tmp_path):
    import re

    p = tmp_path / "c.toml"
    p.write_text(text)
    store = tmp_path / "s.zarr"
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "run", str(p), "--store", str(store)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 2
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and re.search(message, lines[0]), r.stderr
    assert not store.exists()


def test_store_that_is_a_file_exits_2(tmp_path):
    f = tmp_path / "notastore"
    f.write_text("x")
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "run", str(ROOT / "configs/small.toml"), "--store", str(f)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 2 and "is a file" in r.stderr
    assert f.read_text() == "x"


def test_branch_of_unknown_run_exits_2(small_store):
    path, rid = small_store
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "run", "--store", path, "--branch", "nope:1"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 2 and "run = 'nope'" in r.stderr
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "run", "--store", path, "--branch", f"{rid}:999"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 2 and "frame = 999" in r.stderr


def test_a_branch_with_other_parameters_than_its_parent_is_refused(small_store):
    """A [branch] table with parameters that are not its parent's (a run file's) would run the
    parent's grains and store the file's parameters as the branch's own: refused, naming what
    differs, before anything is written; the parent's own parameters run."""
    import dataclasses

    import gkin
    from gkin.study import execute

    path, rid = small_store
    cfg = execute.branch_config(path, rid, 1, "free", increment=0.01)
    other = dataclasses.replace(cfg, seed=cfg.seed + 2, contact=dataclasses.replace(cfg.contact, friction=0.9))
    with pytest.raises(
        config.ConfigError,
        match=rf"parent = '{rid}' in \[branch\]: a branch runs its parent's "
        r"sample and parameters; this configuration differs in "
        r"contact.friction = 0.9 \(the parent's: 0.3\); seed = 5",
    ):
        execute.run(other, path)
    assert other.run_id() not in gkin.open(path).run_ids()


def test_shipped_tab1_config_is_the_paper():
    cfg = config.load(ROOT / "configs/pfc2d_tab1.toml")
    s, c = cfg.sample, cfg.contact
    assert s.n_grains == 2500 and (s.d_min, s.d_max) == (1.8e-3, 2.2e-3)
    assert c.kn == c.ks == 1e8 and c.stiffness_convention == "ball"
    assert c.friction == 0.3 and c.wall_friction == 0.0
    assert cfg.lateral_stress == 1e5 and cfg.compression.velocity == 0.01
    assert cfg.compression.axial_strain == 0.2


def _lattice_max_omega2(k: float, m: float, radius: float) -> float:
    """Largest ω² of the periodic triangular lattice of equal free disks (mass m, inertia
    m R²/2), k_n = k_t = k: Bloch waves over (u_x, u_y, R θ) on a 41 × 41 grid of wave vectors."""
    inv_mass = np.diag([1 / m, 1 / m, 1 / (0.5 * m * radius**2)])
    a1, a2 = np.array([2 * radius, 0.0]), np.array([radius, np.sqrt(3) * radius])
    best = 0.0
    for q1 in np.linspace(0, 1, 41):
        for q2 in np.linspace(0, 1, 41):
            K = np.zeros((3, 3), complex)
            for i1, i2 in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, -1), (-1, 1)):
                n = -(i1 * a1 + i2 * a2) / (2 * radius)  # from the neighbour to the disk
                t = np.array([-n[1], n[0]])
                phase = np.exp(2j * np.pi * (q1 * i1 + q2 * i2))
                # δ_n = (u_i − u_j)·n, δ_t = (u_i − u_j)·t − R(θ_i + θ_j)
                for bi, bj in (((n[0], n[1], 0), (-n[0], -n[1], 0)), ((t[0], t[1], -radius), (-t[0], -t[1], -radius))):
                    K += k * (np.outer(bi, bi) + np.outer(bi, bj) * phase)
            best = max(best, float(np.linalg.eigvals(inv_mass @ K).real.max()))
    return best


def test_stiffness_convention_and_critical_step():
    cfg = config.from_dict({})
    k = contact_stiffness(cfg.contact)
    assert k.kn == 5e7 and k.wall_kn == 5e7  # PFC2D: balls in series
    k2 = contact_stiffness(config.from_dict({"contact": {"stiffness_convention": "contact"}}).contact)
    assert k2.kn == 1e8
    # the critical step is that of the densest packing, the triangular lattice of the lightest
    # disks (Bloch waves), half the one-contact estimate 2 sqrt(m / 6k)
    r = 0.9e-3
    m = 2650 * np.pi * r**2
    w2 = _lattice_max_omega2(5e7, m, r)
    assert critical_time_step(cfg) == pytest.approx(2 / np.sqrt(w2), rel=1e-9)
    assert critical_time_step(cfg) == pytest.approx(0.5 * 2 * (m / (6 * 5e7)) ** 0.5, rel=1e-12)
    # the default step is 0.4 of it (the 0.2 of the one-contact estimate PFC2D users know)
    from gkin.core.timestep import time_step

    assert time_step(cfg) == pytest.approx(0.4 * critical_time_step(cfg))


def test_shipped_tab2_configs_are_the_paper():
    from pathlib import Path

    for shape, code in (("disks", "disk"), ("polygons", "polygon"), ("elongated", "elongated")):
        c = config.load(Path(__file__).resolve().parents[2] / "configs" / f"cd_tab2_{shape}.toml")
        assert c.engine == "cd" and c.sample.shape == code and c.sample.n_grains == 2000
        assert (c.sample.d_min, c.sample.d_max) == (1e-3, 3e-3)
        assert (c.contact.friction, c.contact.wall_friction) == (0.3, 0.0)
        assert c.lateral_stress == 1e4 and c.consolidation.stress == 1e4
        assert c.cd.restitution == 0.0 and c.cd.theta == 0.5 and c.compression.axial_strain == 0.2
        # the same preparation for the three materials: dense, from the same gas fraction
        assert (c.preparation.friction, c.preparation.initial_fraction) == (0.0, 0.3)
    assert c.sample.elongation == 3.0


def test_run_id_of_cd_ignores_what_cd_does_not_read():
    a = config.from_dict({"engine": "cd"})
    assert config.from_dict({"engine": "cd", "contact": {"kn": 5e7}, "time": {"safety": 0.1}}).run_id() == a.run_id()
    assert config.from_dict({"engine": "cd", "contact": {"friction": 0.5}}).run_id() != a.run_id()
    assert config.from_dict({"engine": "cd", "cd": {"tolerance": 1e-3}}).run_id() != a.run_id()
    # and the DEM's run id does not see the contact-dynamics section
    assert config.from_dict({"cd": {"dt": 1e-3}}).run_id() == config.from_dict({}).run_id()


def test_run_id_ignores_backend_and_tracks_physics():
    a = config.from_dict({"backend": {"threads": 2}})
    b = config.from_dict({})
    c = config.from_dict({"contact": {"friction": 0.5}})
    assert a.run_id() == b.run_id() != c.run_id()
