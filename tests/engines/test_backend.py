"""Backend set-up: one ti.init per process, the parallel path, a clear error without a GPU."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from gkin.engines.shared import backend

ROOT = Path(__file__).resolve().parents[2]


def test_init_is_idempotent_and_refuses_a_switch():
    assert backend.init("cpu", 1, "f64") == {"arch": "cpu", "threads": 1, "precision": "f64"}
    with pytest.raises(backend.BackendError, match="already initialised"):
        backend.init("cpu", 2, "f64")


@pytest.mark.skipif(backend.gpu_arch() is not None, reason="this machine has a GPU")
def test_gpu_requested_without_gpu_exits_2(tmp_path):
    store = tmp_path / "s.zarr"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "gkin.cli",
            "run",
            str(ROOT / "configs/small.toml"),
            "--store",
            str(store),
            "--arch",
            "gpu",
            "--quiet",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 2 and "arch = 'gpu'" in r.stderr and "no GPU" in r.stderr
    assert not store.exists()


PARALLEL = r"""
import math, sys, numpy as np
from gkin.engines.shared import backend
backend.init("cpu", 2, "f64")
from gkin.engines.dem import DEM
from gkin.engines.shared.grains import disks
r = 1e-3
g = disks([r, r], 2650.0)
for kernel in ("slabs", "parallel"):
    DEM.FORCE_KERNEL = kernel
    s = DEM.create(g.radius, g.mass, g.inertia, region=(-0.01, -0.01, 0.01, 0.01), skin=0.2 * r, threads=2)
    assert s.kernel == kernel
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
    v = s.state().velocity
    print("DURATION", kernel, n_in * 1e-8 / (math.pi * math.sqrt(g.mass[0] / 2 / 1e8)), "E", (v[1, 0] - v[0, 0]) / 0.2)
    s.release()
"""


@pytest.mark.slow
def test_parallel_kernels_reproduce_the_collision():
    """Both parallel kernels, on two threads: the head-on collision's duration and restitution.
    Two grains in two slabs: grain 1 is the slab kernel's boundary grain (it gathers)."""
    r = subprocess.run([sys.executable, "-c", PARALLEL], capture_output=True, text=True, cwd=ROOT, timeout=600)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("DURATION")]
    assert [ln.split()[1] for ln in lines] == ["slabs", "parallel"], r.stderr[-2000:]
    for ln in lines:
        _, _, ratio, _, e = ln.split()
        assert float(ratio) == pytest.approx(1.0, rel=0.01)
        assert float(e) == pytest.approx(1.0, abs=1e-3)


KERNELS = r"""
import json, sys
import numpy as np
from gkin.engines.shared import backend
backend.init("cpu", 2, "f64")
from gkin.core import config
from gkin.engines.shared.biaxial import BiaxialTest
from gkin.engines.dem import DEM

class Frames:
    def __init__(self):
        self.q = []
    def begin(self, grains, reference):
        pass
    def write_frame(self, frame):
        self.q.append(float(frame.stress[1, 1] - frame.stress[0, 0]))
        self.x = frame.position

cfg = config.from_dict({"seed": 5, "sample": {"n_grains": 150}, "backend": {"threads": 2},
                        "consolidation": {"equilibrium_ratio": 5e-3},
                        "compression": {"velocity": 0.05, "axial_strain": 0.01, "frame_every": 0.0025}})
bt = BiaxialTest(cfg)
bt.prepare()
start = bt.frame().as_dict()
grains, reference = bt.grain_arrays(), bt.reference.as_dict()
bt.release()
out = {}
for kernel in ("serial", "slabs", "parallel"):
    DEM.FORCE_KERNEL = kernel
    t = BiaxialTest(cfg)
    t.restore(grains, reference, start)
    assert t.sys.kernel == kernel
    sink = Frames()
    t.run_frames(sink, 3, t.steps_per_frame(0.0025), {})
    out[kernel] = {"q": sink.q, "x": sink.x.tolist()}
    t.release()
print("KERNELS " + json.dumps(out))
"""


@pytest.mark.slow
def test_parallel_kernels_give_the_serial_kernels_test():
    """A parallel run differs from the serial one only in summation order (the walls' forces,
    summed by slab): from one consolidated sample (150 grains, two threads), 0.75 % of compression
    with each kernel; the deviator curves of both parallel kernels within 0.5 % of the serial
    kernel's."""
    r = subprocess.run([sys.executable, "-c", KERNELS], capture_output=True, text=True, cwd=ROOT, timeout=900)
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("KERNELS ")]
    assert line, r.stderr[-3000:]
    import json

    import numpy as np

    res = json.loads(line[0][len("KERNELS ") :])
    q0 = np.array(res["serial"]["q"])
    assert len(q0) == 4 and np.ptp(q0) > 0.1 * np.max(np.abs(q0))  # the sample was loaded
    for k in ("slabs", "parallel"):
        q = np.array(res[k]["q"])
        assert q.shape == q0.shape
        assert np.max(np.abs(q - q0)) <= 0.005 * np.max(np.abs(q0)), (k, q, q0)
        print(
            k,
            "largest position difference from the serial kernel's:",
            np.max(np.abs(np.array(res[k]["x"]) - np.array(res["serial"]["x"]))),
            "m",
        )
