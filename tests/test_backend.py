"""Backend set-up: one ti.init per process, the parallel path, a clear error without a GPU."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from gkin.engines import backend

ROOT = Path(__file__).resolve().parents[1]


def test_init_is_idempotent_and_refuses_a_switch():
    assert backend.init("cpu", 1, "f64") == {"arch": "cpu", "threads": 1, "precision": "f64"}
    with pytest.raises(backend.BackendError, match="already initialised"):
        backend.init("cpu", 2, "f64")


@pytest.mark.skipif(backend.gpu_arch() is not None, reason="this machine has a GPU")
def test_gpu_requested_without_gpu_exits_2(tmp_path):
    store = tmp_path / "s.zarr"
    r = subprocess.run([sys.executable, "-m", "gkin.cli", "run", str(ROOT / "configs/small.toml"),
                        "--store", str(store), "--arch", "gpu", "--quiet"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2 and "arch = 'gpu'" in r.stderr and "no GPU" in r.stderr
    assert not store.exists()


PARALLEL = r"""
import math, numpy as np
from gkin.engines import backend
backend.init("cpu", 2, "f64")
from gkin.engines.dem import DEM
from gkin.engines.grains import disks
r = 1e-3
g = disks([r, r], 2650.0)
s = DEM.create(g.radius, g.mass, g.inertia, region=(-0.01, -0.01, 0.01, 0.01), skin=0.2 * r, threads=2)
s.dt = 1e-8
s.set_contact(kn=1e8, ks=1e8, mu=0.0)
s.set_walls(kn=1e8, ks=1e8, mu=0.0)
for k, p in enumerate((-1, 1, -1, 1)):
    s.set_wall(k, mode=0, pos=p)
s.set_state(np.array([[-r - 5e-7, 0.0], [r + 5e-7, 0.0]]), velocity=np.array([[0.1, 0.0], [-0.1, 0.0]]))
n_in, started = 0, False
for _ in range(20000):
    d = s.advance(1)
    if d["n_contacts"]:
        started = True; n_in += 1
    elif started:
        break
v = s.state()["velocity"]
print("DURATION", n_in * 1e-8 / (math.pi * math.sqrt(g.mass[0] / 2 / 1e8)), "E", (v[1, 0] - v[0, 0]) / 0.2)
"""


def test_parallel_kernels_reproduce_the_collision():
    r = subprocess.run([sys.executable, "-c", PARALLEL], capture_output=True, text=True, cwd=ROOT, timeout=600)
    line = [l for l in r.stdout.splitlines() if l.startswith("DURATION")]
    assert line, r.stderr[-2000:]
    _, ratio, _, e = line[0].split()
    assert float(ratio) == pytest.approx(1.0, rel=0.01)
    assert float(e) == pytest.approx(1.0, abs=1e-3)
