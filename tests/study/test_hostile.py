"""Hostile but realistic probes (issue 33): one writer whatever the path to the store, no
orphans after the coordinator is killed."""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def test_a_store_through_a_symlink_or_a_file_url_has_the_one_lease(tmp_path):
    from gkin.store.lease import StoreBusy, acquire, held, lease_path

    real = tmp_path / "two.zarr"
    real.mkdir()
    link = tmp_path / "two-link.zarr"
    link.symlink_to(real)
    assert lease_path(str(link)) == lease_path(str(real)) == lease_path(f"file://{real}")
    with held(str(real), "a sweep"):
        for other in (str(link), f"file://{real}", str(tmp_path / "." / "two.zarr")):
            with pytest.raises(StoreBusy, match="in use by a sweep"):
                acquire(other, "gkin run")
    assert not os.path.exists(lease_path(str(real)))


def _take(store, start, attempted, results, k):
    from gkin.store.lease import StoreBusy, acquire, release

    start.wait()
    try:
        path = acquire(store, f"taker {k}")
        results.put(k)
    except StoreBusy:
        path = None
    attempted.wait()  # every taker has tried while the winner still holds it
    release(path)


@pytest.mark.slow
def test_a_dead_holders_lease_goes_to_exactly_one_of_many_takers(tmp_path):
    """Issue 33: read, remove, create let two of three takers hold the lease at once in 2 of 12
    trials. With a lock the system releases at the holder's death, 50 trials of 4 takers."""
    from gkin.store.lease import lease_path

    ctx = mp.get_context("fork")
    store = str(tmp_path / "s.zarr")
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    takers = 4
    for trial in range(50):
        with open(lease_path(store), "w") as f:  # a dead holder's lease
            json.dump({"pid": int(dead.stdout), "host": socket.gethostname(), "command": "gkin sweep", "since": 0}, f)
        start, attempted, results = ctx.Barrier(takers), ctx.Barrier(takers), ctx.Queue()
        procs = [ctx.Process(target=_take, args=(store, start, attempted, results, k)) for k in range(takers)]
        for p in procs:
            p.start()
        for p in procs:
            p.join(30)
        winners = []
        while not results.empty():
            winners.append(results.get())
        assert len(winners) == 1, (trial, winners)
        assert not os.path.exists(lease_path(store))


@pytest.mark.cluster
@pytest.mark.slow
def test_a_worker_writes_nothing_complete_for_a_sweep_that_lost_the_lease(tmp_path):
    from gkin.store import lease

    store = str(tmp_path / "s.zarr")
    path = lease.acquire(store, "sweep one")
    try:
        lease.write_under(store, lease.holder_of(path))
        lease.check_writer(store)  # the coordinator still holds it: fine
        fd = lease._HELD[path]
        with open(path, "w") as f:  # what a sweep after it would write there
            json.dump({"pid": 1, "host": "elsewhere", "since": 1.0, "command": "sweep two"}, f)
        lease._HELD.pop(path)  # (this process plays the worker now)
        with pytest.raises(lease.StoreBusy, match="no longer holds its lease; nothing is marked complete"):
            lease.check_writer(store)
    finally:
        lease._UNDER.clear()
        os.close(fd)
        os.remove(path)


SLOW = """
[sweep]
name = "orphans"
seeds = [1, 2]

[simulation]
[simulation.sample]
n_grains = 150
[simulation.consolidation]
equilibrium_ratio = 5e-3
[simulation.compression]
velocity = 0.0005
axial_strain = 0.02
frame_every = 0.005
"""


@pytest.mark.cluster
@pytest.mark.slow
def test_no_worker_computes_on_after_its_coordinator_is_killed(tmp_path):
    psutil = pytest.importorskip("psutil")
    wf = tmp_path / "slow.toml"
    wf.write_text(SLOW)
    store = tmp_path / "s.zarr"
    p = subprocess.Popen(
        [sys.executable, "-m", "gkin.cli", "sweep", str(wf), "--store", str(store), "--quiet", "--workers", "2"],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        deadline = time.time() + 240
        while time.time() < deadline:  # until both runs are being computed
            runs = list((store / "runs").glob("*/frames")) if (store / "runs").exists() else []
            if len(runs) >= 2:
                break
            time.sleep(0.5)
        else:
            pytest.fail("the sweep's runs never started")
        workers = psutil.Process(p.pid).children(recursive=True)
        assert workers
        os.kill(p.pid, signal.SIGKILL)
        p.wait(10)
        gone, alive = psutil.wait_procs(workers, timeout=10)
        assert not alive, [w.cmdline()[:3] for w in alive]
    finally:
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    for status in (
        json.loads((d / "zarr.json").read_text())["attributes"].get("status")
        for d in (store / "runs").iterdir()
        if (d / "zarr.json").exists()
    ):
        assert status != "complete"


def _gkin(*args):
    r = subprocess.run([sys.executable, "-m", "gkin.cli", *map(str, args)], capture_output=True, text=True, cwd=ROOT)
    return r, [ln for ln in r.stderr.splitlines() if ln.strip()]


@pytest.mark.parametrize("what", ["run", "analysis", "chunk"])
def test_nothing_outside_the_store_is_read_written_or_deleted(small_store, tmp_path, what):
    """Issue 33: a store whose runs/<id> was a link elsewhere had analysis/ created there. A link
    out of the store's tree — to a run, an analysis group, a chunk — is refused in one line by
    every command, and the outside stays as it was."""
    import shutil

    src, rid = small_store
    store = tmp_path / "s.zarr"
    shutil.copytree(src, store)
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    inside = {
        "run": store / "runs" / rid,
        "analysis": store / "runs" / rid / "analysis",
        "chunk": next(
            p
            for p in sorted((store / "runs" / rid / "frames" / "position").rglob("*"))
            if p.is_file() and p.name != "zarr.json"
        ),
    }[what]
    if what == "analysis":
        inside.mkdir(exist_ok=True)
    target = outside / inside.name
    shutil.move(str(inside), str(target))
    inside.symlink_to(target)
    before = sorted((p.relative_to(outside), p.stat().st_size) for p in outside.rglob("*"))
    for cmd in (
        ["analyze", store],
        ["verify", store],
        ["show", store],
        ["run", ROOT / "configs" / "small.toml", "--store", store, "--force"],
    ):
        r, lines = _gkin(*cmd)
        assert r.returncode == 2 and len(lines) == 1 and "symbolic link out of the store" in lines[0], (cmd, r.stderr)
        assert str(inside.relative_to(store)) in lines[0]
    assert sorted((p.relative_to(outside), p.stat().st_size) for p in outside.rglob("*")) == before
    assert inside.is_symlink()


FOREIGN_ATTRS = [
    ("params", [1, 2], "params is list"),
    ("params", {"sample": "big"}, "params.sample is str"),
    ("status", ["complete"], "status is list"),
    ("parent", "abc", "parent is str"),
    ("timings", "fast", "timings is str"),
    ("timings", {"wall_s": -1.0}, "timings.wall_s is float -1.0, not a number >= 0"),
    ("reference", {"width": 0.05, "height": 0, "step": 0}, "reference.height is int 0, not a positive length"),
]


@pytest.mark.parametrize(
    "key,value,said", FOREIGN_ATTRS, ids=[f"{k}-{type(v).__name__}-{i}" for i, (k, v, _) in enumerate(FOREIGN_ATTRS)]
)
def test_a_foreign_run_attribute_is_one_line_and_the_other_runs_go_on(small_store, tmp_path, key, value, said):
    import shutil

    src, rid = small_store
    store = tmp_path / "s.zarr"
    shutil.copytree(src, store)
    meta = store / "runs" / rid / "zarr.json"
    doc = json.loads(meta.read_text())
    doc["attributes"][key] = value
    meta.write_text(json.dumps(doc))
    for cmd in (
        ["show", store],
        ["show", store, "--run", rid, "--entries"],
        ["analyze", store],
        ["export", store, "--format", "extxyz", "--run", rid, "--out", tmp_path / "x"],
    ):
        r, lines = _gkin(*cmd)
        assert "Traceback" not in r.stderr, (cmd, r.stderr[-2000:])
        # a listing names the broken run and goes on; a command for that run fails in one line
        assert r.returncode in ((1, 2) if "--run" in cmd else (0, 1, 2)), (cmd, r.returncode, r.stdout[-500:])
        assert said in r.stdout + r.stderr, (cmd, r.stdout[-800:], r.stderr[-800:])


def test_a_run_named_with_markup_is_shown_as_it_is_named(small_store, tmp_path):
    import shutil

    src, rid = small_store
    store = tmp_path / "s.zarr"
    shutil.copytree(src, store)
    (store / "runs" / rid).rename(store / "runs" / "[red]RUN")
    r, _ = _gkin("show", store)
    assert "[red]RUN" in r.stdout, r.stdout


@pytest.mark.parametrize("value,said", [("inf", "at_strain"), ("nan", "at_strain")])
def test_a_non_finite_number_in_a_workflow_is_named(tmp_path, value, said):
    wf = tmp_path / "w.toml"
    wf.write_text(
        f'[sweep]\nname = "x"\n[simulation]\nbase = "{ROOT / "configs" / "small.toml"}"\n'
        f'[branches]\nat_strain = [{value}]\nconditions = ["blocked"]\nincrement = 0.01\n'
    )
    r, lines = _gkin("sweep", wf, "--store", tmp_path / "s.zarr", "--dry-run")
    assert r.returncode == 2 and len(lines) == 1 and said in lines[0] and "[branches]" in lines[0], r.stderr
    assert not (tmp_path / "s.zarr").exists()


def test_a_base_file_that_is_not_utf8_is_named(tmp_path):
    bad = tmp_path / "latin.toml"
    bad.write_bytes("# réglages\nseed = 1\n".encode("latin-1"))
    wf = tmp_path / "w.toml"
    wf.write_text(f'[sweep]\nname = "x"\n[simulation]\nbase = "{bad}"\n')
    r, lines = _gkin("sweep", wf, "--store", tmp_path / "s.zarr", "--dry-run")
    assert r.returncode == 2 and len(lines) == 1 and "latin.toml" in lines[0] and "UTF-8" in lines[0], r.stderr
    assert "[analysis]" not in lines[0]


@pytest.mark.parametrize("damage", ["no_data_type", "huge_offsets"])
def test_foreign_array_metadata_is_one_line_before_any_allocation(small_store, tmp_path, damage):
    """Issue 33: an array zarr.json without data_type was a traceback; contacts/offsets declaring
    shape [1e12] (its manifest updated to match) exhausted the memory in export and analyze."""
    import shutil
    import zlib

    src, rid = small_store
    store = tmp_path / "s.zarr"
    shutil.copytree(src, store)
    key = "frames/time/zarr.json" if damage == "no_data_type" else "contacts/offsets/zarr.json"
    meta = store / "runs" / rid / key
    doc = json.loads(meta.read_text())
    if damage == "no_data_type":
        doc.pop("data_type")
    else:
        doc["shape"] = [10**12]
    meta.write_text(json.dumps(doc))
    run_meta = store / "runs" / rid / "zarr.json"
    rd = json.loads(run_meta.read_text())
    data = meta.read_bytes()
    rd["attributes"]["manifest"][key] = [len(data), zlib.crc32(data)]  # a matching manifest
    run_meta.write_text(json.dumps(rd))
    said = "no data_type" if damage == "no_data_type" else "more than this machine's memory"
    for cmd in (
        ["show", store],
        ["analyze", store],
        ["export", store, "--format", "lammps-dump", "--run", rid, "--out", tmp_path / "x"],
        ["verify", store],
    ):
        r, _ = _gkin(*cmd)
        assert "Traceback" not in r.stderr and "MemoryError" not in r.stderr, (cmd, r.stderr[-1500:])
        assert said in r.stdout + r.stderr, (cmd, r.stdout[-600:], r.stderr[-600:])


def test_a_metadata_file_linked_to_dev_zero_is_one_line(small_store, tmp_path):
    """Issue 33: a zarr.json symlinked to /dev/zero was a MemoryError in gkin show."""
    import shutil

    src, rid = small_store
    store = tmp_path / "s.zarr"
    shutil.copytree(src, store)
    meta = store / "runs" / rid / "frames" / "time" / "zarr.json"
    meta.unlink()
    meta.symlink_to("/dev/zero")
    r, lines = _gkin("show", store)
    assert r.returncode == 2 and len(lines) == 1 and "symbolic link out of the store" in lines[0], r.stderr[-800:]


def test_a_lease_that_is_a_directory_is_named_as_such(tmp_path):
    from gkin.store.lease import StoreBusy, acquire, lease_path

    store = str(tmp_path / "s.zarr")
    os.mkdir(lease_path(store))
    with pytest.raises(StoreBusy, match="cannot be opened as a file") as e:
        acquire(store, "me")
    assert "in use by" not in str(e.value)
