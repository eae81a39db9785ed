"""Store round trip, status of complete / failed / killed runs, and the zarr layout."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zarr
from helpers import random_frame

import gkin
from gkin.core.frame import Frame
from gkin.store import StoreError, open_store

ROOT = Path(__file__).resolve().parents[2]


def test_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    st = open_store(tmp_path / "s.zarr")
    w = st.create_run("abc", {"params": {"x": 1}})
    n = 7
    grains = {"radius": rng.random(n), "mass": rng.random(n), "inertia": rng.random(n), "shape": np.zeros(n, np.int8)}
    w.begin(grains, {"width": 1.0, "height": 2.0, "step": 0, "region": [0, 0, 1, 2]})
    frames = [random_frame(n, m, k, rng) for k, m in enumerate((5, 0, 9))]
    for f in frames:
        w.write_frame(Frame.from_dict(f))
    run = gkin.open(tmp_path / "s.zarr").run("abc")
    assert run.status == "running" and not run.complete  # not marked yet
    w.complete(timings={"wall_s": 1.0})
    run = gkin.open(tmp_path / "s.zarr", mode="r").run("abc")
    assert run.complete and run.n_frames == 3 and run.params == {"x": 1}
    for name, arr in grains.items():
        np.testing.assert_array_equal(run.grains()[name], arr)
    for k, f in enumerate(frames):
        got = run.frame(k)
        for name in ("time", "step", "strain", "stress", "walls", "position", "velocity", "rotation", "spin"):
            np.testing.assert_array_equal(got[name], f[name])
        c = run.contacts(k)
        for name, arr in f["contacts"].items():
            np.testing.assert_array_equal(c[name], arr)
        wc = run.wall_contacts(k)
        np.testing.assert_array_equal(wc["wall"], f["wall_contacts"]["wall"])
    with pytest.raises(StoreError, match="frame = 3"):
        run.frame(3)


def test_every_array_has_dimension_names(small_store):
    path, rid = small_store
    root = zarr.open_group(path, mode="r")

    def walk(g):
        for _, a in g.arrays():
            yield a
        for _, sub in g.groups():
            yield from walk(sub)

    arrays = list(walk(root))
    assert len(arrays) > 30
    for a in arrays:
        names = a.metadata.dimension_names
        assert names is not None and len(names) == a.ndim and all(names), a.path


def test_frames_beyond_the_commit_marker_are_not_read(tmp_path):
    rng = np.random.default_rng(1)
    st = open_store(tmp_path / "s.zarr")
    w = st.create_run("r", {})
    w.begin({"radius": np.ones(3), "mass": np.ones(3), "inertia": np.ones(3)}, {"region": [0, 0, 1, 1]})
    w.write_frame(Frame.from_dict(random_frame(3, 2, 0, rng)))
    # a crash between writing a frame's arrays and its offsets: only positions got through
    pos = w.g["frames/position"]
    pos.resize((2, 3, 2))
    pos[1] = 1.0
    run = gkin.open(tmp_path / "s.zarr").run("r")
    assert run.n_frames == 1 and len(run.series("position")) == 1


def test_store_path_that_is_a_file(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(StoreError, match="is a file"):
        open_store(f)


def _gkin(*args, **kw):
    return subprocess.run([sys.executable, "-m", "gkin.cli", *args], capture_output=True, text=True, cwd=ROOT, **kw)


LONG = """
seed = 5
[sample]
n_grains = 200
[compression]
velocity = 0.01
axial_strain = 0.2
frame_every = 0.002
"""


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT])
def test_interrupted_run_is_never_complete_and_is_redone(tmp_path, sig):
    cfgp = tmp_path / "long.toml"
    cfgp.write_text(LONG)
    store = tmp_path / "s.zarr"
    # the child gets SIGINT's default disposition, as from a terminal (an ignored SIGINT is
    # inherited, and Python then installs no KeyboardInterrupt handler)
    proc = subprocess.Popen(
        [sys.executable, "-m", "gkin.cli", "run", str(cfgp), "--store", str(store), "--quiet"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.time() + 240
    rid = None
    while time.time() < deadline:
        time.sleep(0.5)
        try:
            runs = list(gkin.open(store, mode="r").runs())
        except Exception:
            continue
        if runs and runs[0].n_frames >= 2:
            rid = runs[0].id
            break
    assert rid is not None, "the run never wrote two frames"
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    run = gkin.open(store, mode="r").run(rid)
    assert not run.complete
    if sig == signal.SIGINT:
        assert proc.returncode == 130
        assert run.status == "failed" and run.attrs["error"] == "interrupted"
    else:
        assert run.status == "running"
    # an incomplete run stays in the store as not complete: the next `gkin run` redoes it
    st = open_store(store)
    assert rid in st and not st.run(rid).complete


def test_frame_is_typed_and_checked(tmp_path):
    """write_frame takes a Frame, whose tables are checked when it is made: a missing field fails
    even with no contacts, and the contact count is the one every field agrees on."""
    from gkin.core.frame import FrameError

    rng = np.random.default_rng(1)
    d = random_frame(4, 0, 0, rng)
    missing = {**d, "contacts": {k: v for k, v in d["contacts"].items() if k != "bonded"}}
    with pytest.raises(FrameError, match="bonded"):
        Frame.from_dict(missing)
    d3 = random_frame(4, 3, 0, rng)
    ragged = {**d3, "contacts": {**d3["contacts"], "fn": np.zeros(2)}}
    with pytest.raises(FrameError, match=r"contacts.fn: 2 rows, the other fields have 3"):
        Frame.from_dict(ragged)
    with pytest.raises(FrameError, match=r"frame.position: shape \(4, 3\)"):
        Frame.from_dict({**d3, "position": np.zeros((4, 3))})
    st = open_store(tmp_path / "t.zarr")
    w = st.create_run("t", {"params": {}})
    w.begin(
        {"radius": np.ones(4), "mass": np.ones(4), "inertia": np.ones(4), "shape": np.zeros(4, np.int8)},
        {"region": [0, 0, 1, 1]},
    )
    with pytest.raises(StoreError, match="must be a gkin.core.frame.Frame"):
        w.write_frame(d3)
    w.write_frame(Frame.from_dict(d3))
    assert len(gkin.open(tmp_path / "t.zarr").run("t").contacts(0)["pair"]) == 3
