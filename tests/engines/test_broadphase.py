"""The neighbour list's parallel build (``NeighbourList(parallel=True)``: the rebuild of the GPU
kernels, gkin.engines.shared.broadphase) is the serial build, entry for entry, on two CPU threads."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]

HARNESS = r'''
import json, sys
import numpy as np
from gkin.engines.shared import backend
backend.init("cpu", 2, "f64")
import taichi as ti
from gkin.engines.shared.broadphase import BONDED, ACTIVE, NeighbourList

N, R0, R1, SKIN = 3000, 0.4e-3, 1.0e-3, 0.2e-3
BOX = (0.0, 0.0, 0.12, 0.05)


@ti.data_oriented
class Owner:
    def __init__(self, parallel):
        fb = ti.FieldsBuilder()
        self.x = ti.Vector.field(2, float)
        self.r = ti.field(float)
        self.tmp = ti.Vector.field(2, float)
        self.tmp1 = ti.field(float)
        fb.dense(ti.i, N).place(self.x, self.r, self.tmp, self.tmp1)
        self.nl = NeighbourList(N, R0, R1, SKIN, BOX, fb, history=2, sort=True, reverse=True,
                                parallel=parallel)
        self.tree = fb.finalize()

    @ti.kernel
    def init_ids(self):
        for i in range(N):
            self.nl.gid[i] = i
            self.nl.slot[i] = i

    @ti.kernel
    def rebuild(self):  # the DEM's order: bin, take the cells' order, move the grains, build
        self.nl.keep_old()
        self.nl.bin(self.x)
        self.nl.take_order()
        for s in range(N):
            self.tmp[s] = self.x[self.nl.order[s]]
            self.tmp1[s] = self.r[self.nl.order[s]]
        for s in range(N):
            self.x[s] = self.tmp[s]
            self.r[s] = self.tmp1[s]
        self.nl.build(self.x, self.r)

    @ti.kernel
    def mark(self, every: ti.i32):
        """Give every ``every``-th pair a history, every 7th of those a bond."""
        for k in range(self.nl.state[0]):
            if k % every == 0:
                self.nl.fs[k] = 1.0 + k
                self.nl.hist[k] = ti.Vector([2.0 * k, -1.0 * k])
                self.nl.flags[k] = ACTIVE
                if k % (7 * every) == 0:
                    self.nl.flags[k] = BONDED | ACTIVE


def dump(o):
    nl = o.nl
    m = int(nl.state[0])
    out = {"state": nl.state.to_numpy().tolist(), "start": nl.start.to_numpy().tolist(),
           "cell_start": nl.cell_start.to_numpy().tolist(), "cell_items": nl.cell_items.to_numpy().tolist(),
           "gid": nl.gid.to_numpy().tolist(), "rev_start": nl.rev_start.to_numpy().tolist(),
           "x": o.x.to_numpy().tolist(), "r": o.r.to_numpy().tolist()}
    for name in ("j", "flags", "fs", "hist", "rev_k"):
        out[name] = getattr(nl, name).to_numpy()[:m].tolist()
    return out


rng = np.random.default_rng(7)
x0 = np.column_stack([rng.uniform(0.001, 0.119, N), rng.uniform(0.001, 0.049, N)])
r0 = rng.uniform(R0, R1, N)
move = rng.uniform(-1.5e-3, 1.5e-3, (N, 2)) * (np.arange(N) % 2)[:, None]  # by slot after the sort
res = {}
for parallel in (False, True):
    o = Owner(parallel)
    o.init_ids()
    o.x.from_numpy(x0)
    o.r.from_numpy(r0)
    o.rebuild()
    o.mark(3)
    first = dump(o)
    # move every grain (the bonded pairs too: some end beyond the cut, their bonds carried over)
    o.x.from_numpy(o.x.to_numpy() + move)
    o.rebuild()
    res[str(parallel)] = {"first": first, "second": dump(o)}
from gkin.engines.shared.scan import blocks, prefix_sum

M = 3 * 512 + 1
src, dst, bs = ti.field(ti.i32, M), ti.field(ti.i32, M + 1), ti.field(ti.i32, blocks(M))


@ti.kernel
def scan(m: ti.i32):
    prefix_sum(src, dst, m, bs)


src.from_numpy(rng.integers(0, 9, M).astype(np.int32))
scans = {}
for m in (0, 1, 511, 512, 513, 1024, M):
    dst.fill(-1)
    scan(m)
    scans[m] = dst.to_numpy()[:m + 1].tolist()
res["scan"] = {"src": src.to_numpy().tolist(), "dst": scans}
print("LISTS " + json.dumps(res))
'''


@pytest.fixture(scope="module")
def harness(tmp_path_factory):
    """The harness's output (one process: one ``ti.init``; its kernels in an importable file)."""
    script = tmp_path_factory.mktemp("broadphase") / "broadphase_harness.py"
    script.write_text(HARNESS)
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, cwd=ROOT, timeout=600)
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("LISTS ")]
    assert line, r.stderr[-3000:]
    return json.loads(line[0][len("LISTS ") :])


def test_the_parallel_build_is_the_serial_build_entry_for_entry(harness):
    """3000 grains in 1265 cells (several blocks of the prefix sums), sorted along the cells,
    with the list by second grain, built twice: after the second build (every other grain moved
    by up to 1.5 mm, some bonded pairs beyond the cut) the cells' contents, the pairs in their
    order, their history (springs, flags, impulses) and the reverse list are the serial build's.
    The list holds every pair within the cut and no other (scipy's k-d tree), bonds beyond it
    aside."""
    from scipy.spatial import cKDTree

    ser, par = harness["False"], harness["True"]
    for build in ("first", "second"):
        for key in ser[build]:
            if key == "state":  # [3]: a bond was found beyond the cut (set by the parallel build only)
                assert ser[build][key][:3] == par[build][key][:3], build
            else:
                assert ser[build][key] == par[build][key], (build, key)
    assert par["first"]["state"][3] == 0 and par["second"]["state"][3] == 1  # no bond, then some beyond
    second = ser["second"]
    n_pairs, overflow, rebuilds, _ = second["state"]
    assert overflow == 0 and rebuilds == 2
    x = np.array(second["x"])
    start, j, flags = np.array(second["start"]), np.array(second["j"]), np.array(second["flags"])
    i = np.repeat(np.arange(len(x)), np.diff(start))
    assert len(i) == n_pairs
    listed = set(zip(i.tolist(), j.tolist()))
    bonded = flags & 4 != 0
    assert bonded.sum() > 0 and (flags[~bonded] & 4 == 0).all()
    radius = np.array(second["r"])
    pairs = cKDTree(x).query_pairs(2 * 1.0e-3 + 0.2e-3, output_type="ndarray")
    d = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1)
    within = pairs[d < radius[pairs[:, 0]] + radius[pairs[:, 1]] + 0.2e-3]
    expected = set(map(tuple, np.sort(within, axis=1).tolist()))
    unbonded = {p for p, b in zip(zip(i.tolist(), j.tolist()), bonded) if not b}
    assert expected - listed == set()
    assert unbonded - expected == set()
    assert len(expected) > 5000


def test_the_blocked_prefix_sum_is_the_serial_one(harness):
    """gkin.engines.shared.scan's prefix sum over 0, 1, a block less one, one block, one more, two
    blocks and 3 blocks + 1 entries (512 a block): numpy's cumulative sum, the total last."""
    res = harness["scan"]
    src = np.array(res["src"])
    assert len(res["dst"]) == 7
    for m, dst in res["dst"].items():
        m = int(m)
        assert dst == np.concatenate([[0], np.cumsum(src[:m])]).tolist(), m
