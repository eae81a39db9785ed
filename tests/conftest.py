"""Shared fixtures: one Taichi initialisation per test process, small real systems (no mocks)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from gkin.core import config
from gkin.engines.shared import backend

# kernels compiled without LLVM's optimisation passes (gkin.engines.shared.backend): the same bits
# (test_reproducible's digests were recorded optimized), compiled ~3x faster; subprocesses and
# dask workers inherit it. GKIN_COMPILE=optimized runs the suite as production runs compile.
os.environ.setdefault("GKIN_COMPILE", "fast")
backend.init("cpu", 1, "f64")
# gkin's own tests see the built-in plugins only (and the modules they name): an installed plugin
# package cannot change their results. Subprocesses and dask workers inherit this; the plugin
# packages' own tests (plugins/*/tests) turn entry points back on.
os.environ["GKIN_ENTRY_POINTS"] = "0"

SMALL = {
    "seed": 3,
    "sample": {"n_grains": 300},
    "preparation": {"friction": 0.0},  # dense, as the Tab. I file
    # quasi-static: I = ε̇ d √(ρ/σ₃) ≈ 4e-5 (between the shipped Tab. I and Tab. II files' 2e-5
    # and 8e-5; at 8e-5 the 300 grains' inertia showed as 1.2 % between Love–Weber and the walls)
    "compression": {"velocity": 0.006, "axial_strain": 0.08, "frame_every": 0.005},
}


def pytest_xdist_auto_num_workers(config) -> int:
    """``-n auto`` (pyproject's addopts): one worker per CPU this process may run on. xdist's own
    count (psutil's) is the host's, which in a container limited to 2 CPUs can be 64."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


# fixtures that simulate a biaxial test, start a cluster or run a harness in a subprocess (tens
# of seconds each, per module or per worker): a test that uses one is "slow", left out of the
# fast tier (pytest -m "not slow"), which keeps the unit and closed-form tests
HEAVY_FIXTURES = {
    "small_store",
    "cd_store",
    "stored",
    "harness",
    "compared",
    "analysed",
    "exported",
    "tiny_store",
    "replicas",
    "cluster",
}


def pytest_collection_modifyitems(config, items) -> None:
    for item in items:
        if HEAVY_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.slow)


def small_config(**over) -> config.RunConfig:
    d = {k: (dict(v) if isinstance(v, dict) else v) for k, v in SMALL.items()}
    for sec, vals in over.items():
        if isinstance(vals, dict):
            d.setdefault(sec, {}).update(vals)
        else:
            d[sec] = vals
    return config.from_dict(d)


def _copy(master, tmp_path_factory, name: str):
    """A module's own copy of a session store: a module may add runs or analyses to it without
    another module ever seeing them (results never depend on test order)."""
    path, rid = master
    dst = tmp_path_factory.mktemp(name) / Path(path).name
    shutil.copytree(path, dst)
    return str(dst), rid


@pytest.fixture(scope="session")
def _small_master(tmp_path_factory):
    """One complete few-hundred-grain biaxial test (free rotation), computed once and only copied."""
    from gkin.study import execute

    path = str(tmp_path_factory.mktemp("store") / "small.zarr")
    res = execute.run(small_config(), path)
    return path, res.run_id


@pytest.fixture(scope="module")
def small_store(_small_master, tmp_path_factory):
    """This module's copy of the small store: (path, run id)."""
    return _copy(_small_master, tmp_path_factory, "small")


# the same sample, test and loading as SMALL, with rigid grains (contact dynamics)
CD_SMALL = {"engine": "cd", "cd": {"dt": 5e-5}, "consolidation": {"check_every": 500}}


@pytest.fixture(scope="session")
def _cd_master(tmp_path_factory):
    from gkin.study import execute

    path = str(tmp_path_factory.mktemp("cdstore") / "cd.zarr")
    res = execute.run(small_config(**CD_SMALL), path)
    return path, res.run_id


@pytest.fixture(scope="module")
def cd_store(_cd_master, tmp_path_factory):
    """This module's copy of a store with one complete contact-dynamics biaxial test of the
    SMALL sample."""
    return _copy(_cd_master, tmp_path_factory, "cd")


def far_walls(sys, size: float = 1.0) -> None:
    """Put the four walls far away (unit tests of grain–grain contacts)."""
    from gkin.engines.shared.walls import FIXED

    for k, p in enumerate((-size, size, -size, size)):
        sys.set_wall(k, mode=FIXED, pos=p)


def two_disks(r=1e-3, density=2650.0, *, kn=1e8, ks=1e8, mu=0.3, dt=1e-8, **contact):
    """Two equal disks, contact stiffnesses kn, ks (N/m), no gravity, walls far away."""
    from gkin.engines.dem import DEM
    from gkin.engines.shared.grains import disks

    g = disks([r, r], density)
    sys = DEM.create(g.radius, g.mass, g.inertia, region=(-0.01, -0.01, 0.01, 0.01), skin=0.2 * r)
    sys.dt = dt
    sys.set_contact(kn=kn, ks=ks, mu=mu, **contact)
    sys.set_walls(kn=kn, ks=ks, mu=0.0)
    sys.set_gravity((0.0, 0.0))
    far_walls(sys)
    return sys, g
