"""A complete run's manifest: gkin verify names missing, truncated and altered chunks; analyses
refuse a damaged run instead of reading zeros (issue 12)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def tiny_store(tmp_path_factory):
    from gkin.core import config
    from gkin.study import execute

    path = tmp_path_factory.mktemp("integrity") / "t.zarr"
    cfg = config.from_dict(
        {
            "seed": 5,
            "sample": {"n_grains": 150},
            "consolidation": {"equilibrium_ratio": 5e-3},
            "compression": {"velocity": 0.05, "axial_strain": 0.015, "frame_every": 0.005},
        }
    )
    rid = execute.run(cfg, str(path)).run_id
    return path, rid


def _copy(src, tmp_path):
    dst = tmp_path / "copy.zarr"
    shutil.copytree(src, dst)
    return dst


def _verify(store, *extra):
    return subprocess.run(
        [sys.executable, "-m", "gkin.cli", "verify", str(store), *extra],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={"COLUMNS": "200", "PATH": ""},
    )


def test_an_intact_run_verifies(tiny_store):
    import gkin

    path, rid = tiny_store
    man = gkin.open(path).run(rid).attrs["manifest"]
    assert "frames/position/c/2/0/0" in man and all(len(v) == 2 for v in man.values())
    r = _verify(path)
    assert r.returncode == 0, r.stdout + r.stderr


def test_a_deleted_chunk_is_named_and_not_analysed_as_zeros(tiny_store, tmp_path):
    from gkin.analysis.evaluate import evaluate_run

    path, rid = tiny_store
    store = _copy(path, tmp_path)
    (store / "runs" / rid / "frames" / "position" / "c" / "2" / "0" / "0").unlink()
    for extra in ((), ("--quick",)):
        r = _verify(store, *extra)
        assert r.returncode == 1 and f"{rid}: missing frames/position/c/2/0/0" in r.stdout, r.stdout
    rows = evaluate_run(str(store), rid)
    assert len(rows) == 1 and rows[0]["status"] == "failed" and "missing frames/position/c/2/0/0" in rows[0]["error"]
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "analyze", str(store)], capture_output=True, text=True, cwd=ROOT
    )
    assert r.returncode == 1 and "damaged" in r.stdout and "Traceback" not in r.stderr


def test_a_truncated_and_an_altered_chunk(tiny_store, tmp_path):
    from gkin.analysis.evaluate import evaluate_run

    path, rid = tiny_store
    store = _copy(path, tmp_path)
    chunk = store / "runs" / rid / "frames" / "rotation" / "c" / "1" / "0"
    data = chunk.read_bytes()
    chunk.write_bytes(data[: len(data) // 2])
    r = _verify(store, "--quick")
    assert r.returncode == 1 and "truncated frames/rotation/c/1/0" in r.stdout
    rows = evaluate_run(str(store), rid)  # no zstd traceback: refused before decoding
    assert rows[0]["status"] == "failed" and "truncated frames/rotation/c/1/0" in rows[0]["error"]
    chunk.write_bytes(data[:-1] + bytes([data[-1] ^ 0xFF]))  # same size, one byte flipped
    r = _verify(store)
    assert r.returncode == 1 and "altered frames/rotation/c/1/0 (CRC-32 differs)" in r.stdout
    # an ordinary read fails on zstd's checksum instead of returning altered numbers
    import gkin
    from gkin.store import StoreError

    run = gkin.open(store).run(rid)
    run.frame(0)
    with pytest.raises(StoreError, match="frames/rotation cannot be decoded"):
        run.frame(1)


def test_bad_array_metadata_is_named(tiny_store, tmp_path):
    path, rid = tiny_store
    store = _copy(path, tmp_path)
    (store / "runs" / rid / "frames" / "spin" / "zarr.json").write_text("{ not json")
    r = _verify(store)
    assert r.returncode == 1 and "frames/spin/zarr.json" in r.stdout


TINY_TOML = """seed = 5
[sample]
n_grains = 150
[consolidation]
equilibrium_ratio = 5e-3
[compression]
velocity = 0.05
axial_strain = 0.015
frame_every = 0.005
"""


@pytest.mark.slow
def test_force_killed_midway_leaves_the_old_run_and_its_analyses(tiny_store, tmp_path):
    import os
    import signal
    import time

    import gkin
    from gkin.analysis.evaluate import evaluate_run

    path, rid = tiny_store
    store = _copy(path, tmp_path)
    evaluate_run(str(store), rid)
    before = {p: p.read_bytes() for p in (store / "runs" / rid).rglob("*") if p.is_file()}
    cfgp = tmp_path / "tiny.toml"
    cfgp.write_text(TINY_TOML)
    proc = subprocess.Popen(
        [sys.executable, "-m", "gkin.cli", "run", str(cfgp), "--store", str(store), "--force", "--quiet"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    frames = store / "staging" / rid / "frames" / "position" / "c"
    t0 = time.time()
    while not (frames.exists() and any(frames.iterdir())) and time.time() - t0 < 120 and proc.poll() is None:
        time.sleep(0.05)
    assert proc.poll() is None, "the replacement finished before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    after = {p: p.read_bytes() for p in (store / "runs" / rid).rglob("*") if p.is_file()}
    assert after == before  # the old run, byte for byte, analyses included
    run = gkin.open(store).run(rid)
    assert run.complete and all(x["status"] == "skipped" for x in evaluate_run(str(store), rid))
    # run to the end, --force swaps the new run in (same physics: the same frames)
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "run", str(cfgp), "--store", str(store), "--force", "--quiet"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    assert not (store / "staging" / rid).exists()
    new = gkin.open(store).run(rid)
    assert new.complete and "analysis" not in new.g and _verify(store).returncode == 0


@pytest.mark.slow
def test_a_run_with_bad_metadata_is_named_and_the_others_go_on(tiny_store, tmp_path):
    path, rid = tiny_store
    store = _copy(path, tmp_path)
    shutil.copytree(store / "runs" / rid, store / "runs" / "0123456789ab")
    (store / "runs" / "0123456789ab" / "zarr.json").write_text("{ not json")
    env = {"COLUMNS": "200", "PATH": ""}
    for cmd in (
        ["show", str(store)],
        ["analyze", str(store)],
        ["report", str(store), "--out", str(tmp_path / "rep"), "--quiet"],
    ):
        r = subprocess.run([sys.executable, "-m", "gkin.cli", *cmd], capture_output=True, text=True, cwd=ROOT, env=env)
        assert r.returncode == 0, (cmd, r.stdout, r.stderr)
        assert "runs/0123456789ab/zarr.json" in r.stdout + r.stderr and "Traceback" not in r.stderr, cmd
        if cmd[0] == "show":
            assert rid in r.stdout
    assert "0123456789ab: unreadable" in (tmp_path / "rep" / "index.html").read_text()
    r = _verify(store)
    assert r.returncode == 1 and "runs/0123456789ab/zarr.json" in r.stdout


def test_bad_root_metadata_is_one_line(tiny_store, tmp_path):
    path, _ = tiny_store
    store = _copy(path, tmp_path)
    (store / "zarr.json").write_text("{ not json")
    r = subprocess.run([sys.executable, "-m", "gkin.cli", "show", str(store)], capture_output=True, text=True, cwd=ROOT)
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "zarr.json" in lines[0], r.stderr


def test_reading_a_missing_chunk_of_a_complete_run_raises_instead_of_zeros(tiny_store, tmp_path):
    import gkin
    from gkin.store import StoreError

    path, rid = tiny_store
    store = _copy(path, tmp_path)
    (store / "runs" / rid / "frames" / "position" / "c" / "2" / "0" / "0").unlink()
    (store / "runs" / rid / "contacts" / "offsets" / "c" / "0").unlink()
    run = gkin.open(store).run(rid)
    run.frame(1)  # intact frames still read
    with pytest.raises(StoreError, match="chunk frames/position/c/2/0/0 is missing"):
        run.frame(2)
    with pytest.raises(StoreError, match="chunk frames/position/c/2/0/0 is missing"):
        run.series("position")
    with pytest.raises(StoreError, match="chunk contacts/offsets/c/0 is missing"):
        run.contacts(0)


@pytest.mark.slow
def test_a_damaged_analysis_entry_is_named_recomputed_and_never_served(tiny_store, tmp_path):
    """Issue 33: an entry records its chunks' sizes and CRCs when it completes; a deleted chunk
    is named by verify (both modes), refused when read, and recomputed by the next analysis; a
    flipped byte is named by verify's CRCs."""
    import numpy as np

    import gkin
    from gkin.analysis.evaluate import evaluate_run
    from gkin.store import StoreError

    path, rid = tiny_store
    store = _copy(path, tmp_path)
    evaluate_run(str(store), rid)
    assert _verify(store).returncode == 0
    good = gkin.open(str(store)).run(rid).analysis("run/rotation")
    entry = store / "runs" / rid / "analysis" / "run" / "rotation"
    chunks = sorted(p for p in entry.rglob("*") if p.is_file() and "c" in p.relative_to(entry).parts)
    assert chunks
    gone = chunks[0]
    key = gone.relative_to(entry).as_posix()
    gone.unlink()
    for extra in ((), ("--quick",)):
        r = _verify(store, *extra)
        assert r.returncode == 1 and f"{rid}: analysis/run/rotation: missing {key}" in r.stdout, r.stdout
    with pytest.raises(StoreError, match="run/rotation.*damaged.*missing"):
        gkin.open(str(store)).run(rid).analysis("run/rotation")
    rows = {r["name"]: r["status"] for r in evaluate_run(str(store), rid)}
    assert rows["run/rotation"] == "complete" and rows["run/sliding"] == "skipped"
    again = gkin.open(str(store)).run(rid).analysis("run/rotation")
    for name, v in good.items():
        if name != "attrs":
            np.testing.assert_array_equal(again[name], v)
    assert _verify(store).returncode == 0
    flip = chunks[-1]
    data = bytearray(flip.read_bytes())
    data[len(data) // 2] ^= 0xFF
    flip.write_bytes(bytes(data))
    r = _verify(store)
    assert r.returncode == 1 and f"analysis/run/rotation: altered {flip.relative_to(entry).as_posix()}" in r.stdout
