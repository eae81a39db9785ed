"""The parallel contact-dynamics solver (gkin.engines.cd.parallel) against the serial one, on two
threads in a subprocess (one ``ti.init`` per process): the ``threads`` kernel (persistent CPU
threads) and the ``colours`` kernel (the GPU's, run on Taichi's CPU backend here)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import CD_SMALL, SMALL

pytestmark = [pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = r"""
import json, sys
import numpy as np
from gkin.engines.shared import backend
backend.init("cpu", 2, "f64")
import gkin
from gkin.core import config
from gkin.engines.shared.biaxial import BiaxialTest
from gkin.engines.cd import ContactDynamics

path, rid, base = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
run = gkin.open(path).run(rid)


class Frames(list):
    def begin(self, grains, reference):
        pass

    def write_frame(self, frame):
        self.append(frame)


def system(kernel, **cd):
    ContactDynamics.FORCE_KERNEL = kernel
    cfg = config.from_dict({**base, "backend": {"threads": 2}, **cd})
    t = BiaxialTest(cfg)
    return t, cfg


out = {"step": {}, "curve": {}}
for tol in (1e-6, 1e-8):  # frictionless: one step from a loaded frame
    for kernel in ("serial", "threads", "colours"):
        t, cfg = system(kernel, cd={**base["cd"], "tolerance": tol, "max_iterations": 100000},
                        contact={"friction": 0.0})
        t.restore(run.grains(), run.attrs["reference"], run.state(2))
        assert t.sys.kernel == kernel
        t.sys.set_condition("free")
        d = t.sys.advance(1)
        rec = {"v": t.sys.state().velocity.tolist(), "f": t.sys.wall_state().force.tolist(),
               "residual": d["residual"], "iterations": d["iterations"]}
        t.sys.advance(1)  # a second step: its averaging window must start from zero sums again
        rec["f_second"] = t.sys.wall_state().force.tolist()
        if kernel != "serial":
            ls = t.sys.lane_start.to_numpy()
            nl = int(t.sys.ist[t.sys.IST.NX] * t.sys.ist[t.sys.IST.NY])
            rec["lanes"] = nl
            rec["lane_sizes"] = np.diff(ls[:nl + 2]).tolist()
        out["step"][f"{kernel}-{tol:g}"] = rec
        t.release()
for kernel, order in (("serial", "forward"), ("serial", "backward"), ("threads", "forward")):  # frictional
    t, cfg = system(kernel, cd={**base["cd"], "sweep_order": order})
    t.restore(run.grains(), run.attrs["reference"], run.state(0))
    t.sys.set_condition("free")
    fr = Frames()
    t.run_frames(fr, 6, t.steps_per_frame(0.0025), {})
    s = -np.array([f.stress for f in fr[1:]])
    out["curve"][f"{kernel}-{order}"] = ((s[:, 1, 1] - s[:, 0, 0]) / (s[:, 1, 1] + s[:, 0, 0])).tolist()
    t.release()
# the threads kernel runs the same whatever the threads' timing: twice 300 steps from one state
ContactDynamics.FORCE_KERNEL = "threads"
xs = []
for rep in range(2):
    t, cfg = system("threads")
    t.restore(run.grains(), run.attrs["reference"], run.state(0))
    t.sys.set_condition("free")
    x0 = t.sys.state().position
    t.sys.advance(300)
    xs.append(t.sys.state().position)
    t.release()
out["repeat_difference"] = float(np.abs(xs[1] - xs[0]).max())
out["repeat_moved"] = float(np.abs(xs[0] - x0).max())
print("PARALLEL " + json.dumps(out))
"""


@pytest.fixture(scope="module")
def compared(cd_store):
    base = {**SMALL, **CD_SMALL}
    r = subprocess.run(
        [sys.executable, "-c", SCRIPT, cd_store[0], cd_store[1], json.dumps(base)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=900,
    )
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("PARALLEL ")]
    assert line, r.stderr[-3000:]
    return json.loads(line[0][len("PARALLEL ") :])


def test_frictionless_step_is_the_serial_solvers(compared):
    """Frictionless, one step is a convex problem whose velocities are unique: both parallel
    kernels give the serial solver's velocities to what the tolerance leaves (the bound the sweep
    orders are held to in test_cd_biaxial; measured 1e-7 and 2e-7 of the fastest grain's speed at
    1e-8), 100× closer at a 100× tighter tolerance, and its walls' forces within 500× the
    tolerance (measured 1.4e-4 and 1.6e-4 at 1e-6 on the sample at rest of issue 30; 2e-7 at
    1e-8: they converge with it); a second step's walls' forces (its averaging window restarted) within 1e-3. The
    partition is not trivial: several lanes, and walls in the serial lane."""
    st = compared["step"]
    for kernel in ("threads", "colours"):
        diff = {}
        for tol in (1e-6, 1e-8):
            ref, got = st[f"serial-{tol:g}"], st[f"{kernel}-{tol:g}"]
            assert got["residual"] < tol and ref["residual"] < tol
            v0, v = np.array(ref["v"]), np.array(got["v"])
            diff[tol] = float(np.abs(v - v0).max())
            assert diff[tol] <= 500 * tol * np.abs(v0).max(), (kernel, tol)
            np.testing.assert_allclose(got["f"], ref["f"], rtol=500 * tol)
            # the second step starts from states that differ by the first's tolerance
            np.testing.assert_allclose(got["f_second"], ref["f_second"], rtol=1e-3)
            assert got["lanes"] >= 2 and got["lane_sizes"][-1] > 0
        assert diff[1e-8] <= 0.05 * diff[1e-6], (kernel, diff)


def test_frictional_test_gives_the_serial_solvers_response(compared):
    """With friction the impulses are not unique (rigid grains) and a changed sweep order alone
    moves the 300 grains' stress ratio by up to 0.04 from frame to frame: the threads kernel over
    1.5 % of compression stays as close to the serial solver's curve as the serial solver in the
    backward order does (mean |Δ(σ1−σ3)/(σ1+σ3)| within 2× of it; measured 0.013 and 0.015 over
    2 %), and its mobilised friction angle within 1° (measured 0.4°; the issue's 0.5° on the
    peak is measured on 2000 grains, benchmarks/log/2026-12-15_to_18.md)."""
    cv = {k: np.array(v) for k, v in compared["curve"].items()}
    ref = cv["serial-forward"]
    scatter = float(np.mean(np.abs(cv["serial-backward"] - ref)))
    dev = float(np.mean(np.abs(cv["threads-forward"] - ref)))
    print(f"mean |Δq|: threads {dev:.4f}, serial backward {scatter:.4f}")
    assert 0 < dev <= 2 * max(scatter, 0.005)
    angle = {k: np.degrees(np.arcsin(np.mean(v))) for k, v in cv.items()}
    assert abs(angle["threads-forward"] - angle["serial-forward"]) <= 1.0, angle


def test_threads_kernel_is_deterministic(compared):
    """The threads kernel's list, lanes and sums do not depend on the threads' timing (regions
    moved in thread order, each lane swept by one thread, per-thread parts added in thread
    order): two runs of 300 steps from one state end bit for bit at the same positions. (A missing barrier between two phases split differently over
    the threads — the bodies' prediction and the polygons' vertices — once made two polygon runs
    differ by 2e-5 m in 200 steps; checked since with 3 runs of 200 steps of the 2000 Tab. II
    polygons, equal to the bit.)"""
    assert compared["repeat_moved"] > 0
    assert compared["repeat_difference"] == 0.0
