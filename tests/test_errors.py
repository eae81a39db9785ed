"""Bad input and bad surroundings: one line naming what and where, the right exit status, and
nothing written (issue 12, items 6–8)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import ctrl_c_mid_run

ROOT = Path(__file__).resolve().parents[1]


def _gkin(*args, cwd=ROOT, env=None):
    import os

    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        env={**os.environ, **(env or {})},
        timeout=600,
    )  # (a hang fails, not waits)
    return r, [l for l in r.stderr.splitlines() if l.strip()]


@pytest.mark.parametrize(
    "content,message",
    [
        (b"seed = 1 # \xff\xfe\n", "not UTF-8 text"),
        (b"seed = 1\n[sample]\nd_min = 1e-300\nd_max = 1e-300\n", "d_min = 1e-300 in [sample]: must be >= 1e-06"),
        (b"seed = 1\n[sample]\nd_min = 1e300\nd_max = 1e300\n", "d_min = 1e+300 in [sample]: must be <= 1"),
        (b"seed = 1\n[sample]\nn_grains = 10000000\n", "n_grains = 10000000 in [sample]: needs about"),
        # a strain the run cannot end at (it stopped at the nearest frame and called itself complete)
        (
            b"[compression]\naxial_strain = 0.0124\nframe_every = 0.005\n",
            "axial_strain = 0.0124 in [compression]: must be a whole number of frames of frame_every = 0.005 "
            "(the nearest: 0.01 or 0.015)",
        ),
        (
            b"[compression]\naxial_strain = 0.01\nframe_every = 0.005\n[branch]\nparent = 'x'\nframe = 1\n"
            b"increment = 0.002\n",
            "frame_every = 0.005 in [branch] (the parent",
        ),
        (
            b"[compression]\naxial_strain = 0.01\nframe_every = 0.005\n[branch]\nparent = 'x'\nframe = 1\n"
            b"increment = 0.0075\nframe_every = 0.005\n",
            "increment = 0.0075 in [branch]: must be a whole number",
        ),
    ],
)
def test_bad_run_config_is_one_line_and_writes_nothing(content, message, tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_bytes(content)
    store = tmp_path / "s.zarr"
    r, lines = _gkin("run", cfg, "--store", store, "--quiet")
    assert r.returncode == 2 and len(lines) == 1 and message in lines[0], r.stderr
    assert not store.exists()


def test_a_branch_past_the_end_of_strain_is_one_line_and_writes_nothing(small_store):
    """A branch that would end at an axial strain of 1 or more (the walls would cross: an increment
    of 0.995 once ran, walls crossed, and was marked complete): one line from the stored parent's
    frame strain, exit 2, no run added."""
    import gkin

    path, rid = small_store
    before = gkin.open(path).run_ids()
    last = gkin.open(path).run(rid).n_frames - 1
    r, lines = _gkin("run", "--store", path, "--branch", f"{rid}:{last}", "--increment", "0.95", "--quiet")
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert re.search(
        rf"increment = 0.95 in \[branch\]: the parent's frame {last} is at axial strain 0.08\d*, so "
        r"the branch would end at 1.03\d*; it must end below 1",
        lines[0],
    ), lines
    assert gkin.open(path).run_ids() == before


def test_memory_store_is_refused(tmp_path):
    r, lines = _gkin("sweep", ROOT / "workflows" / "quick.toml", "--store", "memory://x")
    assert r.returncode == 2 and len(lines) == 1 and "memory://" in lines[0]


@pytest.mark.slow
@pytest.mark.parametrize("address", ["tcp://127.0.0.1:1", "garbage", "http://127.0.0.1:1"])
def test_unreachable_scheduler_is_one_line_and_writes_nothing(address, tmp_path):
    store = tmp_path / "s.zarr"
    r, lines = _gkin("sweep", ROOT / "workflows" / "quick.toml", "--store", store, "--scheduler", address, "--quiet")
    assert r.returncode == 1 and len(lines) == 1 and f"scheduler = {address!r}: cannot connect" in lines[0], r.stderr
    assert not store.exists()


BAD_PLUGINS = {
    "misspelt": (
        "import gkin.analysis\n@gkin.analysis.hookimpl\ndef gkin_run_analysis():\n    return []\n",
        "unknown hook 'gkin_run_analysis'",
    ),
    "not_items": (
        "import gkin.analysis\n@gkin.analysis.hookimpl\ndef gkin_run_analyses():\n    return [42]\n",
        "returned 42, not a RunAnalysis",
    ),
    "raising": ("raise RuntimeError('boom')\n", "raised on import (RuntimeError: boom)"),
}


@pytest.mark.parametrize("name", sorted(BAD_PLUGINS))
def test_bad_plugin_module_is_one_line(name, small_store, tmp_path):
    code, message = BAD_PLUGINS[name]
    (tmp_path / f"gkinbad_{name}.py").write_text(code)
    path, _ = small_store
    r, lines = _gkin("analyze", path, "--plugin", f"gkinbad_{name}", env={"PYTHONPATH": str(tmp_path)})
    assert r.returncode == 2 and len(lines) == 1 and message in lines[0], r.stderr


@pytest.mark.parametrize(
    "args, message",
    [
        (["--workers", "-1"], "workers = -1: must be >= 1"),  # (it hung)
        (["--workers", "0"], "workers = 0: must be >= 1"),
        (
            ["--strain-window", "0.003"],
            "strain_window = 0.003: run {rid} stores a frame every 0.005 of axial strain; "
            "the window must be a whole number of them",
        ),
        (
            ["--strain-window", "0.5"],
            "strain_window = 0.5: longer than every run (the longest covers 0.08 of axial "
            "strain): no increment to evaluate",
        ),
    ],
    ids=["workers-negative", "workers-zero", "window-not-frames", "window-too-long"],
)
def test_bad_analyze_options_are_one_line_and_write_nothing(small_store, args, message):
    import gkin

    path, rid = small_store
    before = (
        sorted(gkin.open(path).run(rid).g["analysis"].group_keys()) if "analysis" in gkin.open(path).run(rid).g else []
    )
    r, lines = _gkin("analyze", path, *args)
    assert r.returncode == 2 and len(lines) == 1 and message.format(rid=rid) in lines[0], r.stderr
    run = gkin.open(path).run(rid)
    assert (sorted(run.g["analysis"].group_keys()) if "analysis" in run.g else []) == before


def test_an_estimator_returning_a_3x3_gradient_fails_its_entry_only(small_store):
    import numpy as np

    from gkin.analysis import StrainEstimator, hookimpl
    from gkin.analysis import plugins as plugins_mod
    from gkin.analysis.evaluate import evaluate_run

    class Plugin:
        @hookimpl
        def gkin_strain_estimators(self):
            return [StrainEstimator("three_by_three", pairs=lambda l, dl: np.eye(3))]

    pm = plugins_mod.manager(entry_points=False)
    pm.register(Plugin(), name="three")
    path, rid = small_store
    rows = {r["name"]: r for r in evaluate_run(path, rid, plugins=["three_by_three", "contact"], pm=pm)}
    bad = rows["estimate/contact/centres/three_by_three"]
    assert bad["status"] == "failed" and "shape (3, 3), must be (2, 2)" in bad["error"]
    assert rows["distribution/contact/centres"]["status"] in ("complete", "skipped")


def test_unknown_store_protocol_is_one_line():
    r, lines = _gkin("show", "foo://bucket/s.zarr")
    assert r.returncode == 2 and len(lines) == 1 and "unknown protocol 'foo'" in lines[0], r.stderr


@pytest.mark.slow
def test_a_run_that_cannot_consolidate_is_one_line_and_recorded(tmp_path):
    import gkin

    cfg = tmp_path / "c.toml"
    cfg.write_text(
        "seed = 7\n[sample]\nn_grains = 150\n[consolidation]\nmax_steps = 1\ncheck_every = 1\n"
        "[compression]\naxial_strain = 0.005\nframe_every = 0.005\n"
    )
    store = tmp_path / "s.zarr"
    r, lines = _gkin("run", cfg, "--store", store, "--quiet")
    assert r.returncode == 1 and len(lines) == 1 and "run failed:" in lines[0] and "Traceback" not in r.stderr, r.stderr
    (run,) = gkin.open(store).runs()
    assert run.status == "failed" and "ConsolidationError" in run.attrs["error"]


def test_a_foreign_zarr_store_is_refused_and_left_untouched(tmp_path):
    import zarr

    store = tmp_path / "foreign.zarr"
    g = zarr.open_group(str(store), mode="w", zarr_format=3)
    g.attrs["owner"] = "someone else"
    runs = g.require_group("runs").require_group("abc")
    runs.attrs["status"] = "complete"
    before = sorted((p.relative_to(store), p.read_bytes()) for p in store.rglob("*") if p.is_file())
    for cmd in (
        ["analyze", store],
        ["sweep", ROOT / "workflows" / "quick.toml", "--store", store, "--quiet"],
        ["show", store],
    ):
        r, lines = _gkin(*cmd)
        assert r.returncode == 2 and len(lines) == 1 and "not made by gkin" in lines[0], (cmd, r.stderr)
    after = sorted((p.relative_to(store), p.read_bytes()) for p in store.rglob("*") if p.is_file())
    assert after == before and not (tmp_path / "foreign.zarr.lease").exists()


def test_a_plugin_calling_sys_exit_fails_its_entry_only(small_store):
    import sys as _sys

    from gkin.analysis import RunAnalysis, hookimpl
    from gkin.analysis import plugins as plugins_mod
    from gkin.analysis.evaluate import evaluate_run

    class Plugin:
        @hookimpl
        def gkin_run_analyses(self):
            return [RunAnalysis("exits", lambda run: _sys.exit(3))]

    pm = plugins_mod.manager(entry_points=False)
    pm.register(Plugin(), name="exiting")
    path, rid = small_store
    rows = {r["name"]: r for r in evaluate_run(path, rid, plugins=["exits"], pm=pm)}
    assert rows["run/exits"]["status"] == "failed" and "SystemExit" in rows["run/exits"]["error"]


def test_a_runs_array_is_one_line(tmp_path):
    import numpy as np

    import gkin

    store = tmp_path / "s.zarr"
    st = gkin.open(store)  # a gkin store ...
    del st.root["runs"]
    a = st.root.create_array("runs", shape=(3,), dtype="f8", dimension_names=("x",))  # ... whose runs is an array
    a[...] = np.arange(3.0)
    r, lines = _gkin("show", store)
    assert r.returncode == 2 and len(lines) == 1 and "'runs' is an array" in lines[0], r.stderr


@pytest.mark.slow
def test_ctrl_c_of_a_sweep_says_what_is_kept(tmp_path):
    store = tmp_path / "s.zarr"
    rc, err = ctrl_c_mid_run(["sweep", ROOT / "workflows" / "quick.toml", "--store", store, "--quiet"], store, ROOT)
    lines = [l for l in err.splitlines() if l.strip() and "distributed" not in l]
    assert rc == 130 and any("interrupted; complete runs are kept" in l for l in lines), err
    assert "/gkin/" not in err  # no gkin traceback (distributed may log its own teardown)


def test_a_read_only_store_is_one_line_before_any_worker_starts(tmp_path):
    """A store on a read-only file system (a bind mount here; skipped where mounting is not
    allowed): gkin analyze, with two runs (the dask path), and gkin run fail in one line, exit
    1, before any worker starts (analyze printed each worker's 'Compute Failed' block first)."""
    from gkin import testing

    ro = tmp_path / "ro.zarr"
    for seed in (1, 2):
        testing.synthetic_store(ro, n_grains=40, n_frames=2, seed=seed)
    mounted = (
        subprocess.run(["mount", "--bind", str(ro), str(ro)], capture_output=True).returncode == 0
        and subprocess.run(["mount", "-o", "remount,bind,ro", str(ro)], capture_output=True).returncode == 0
    )
    try:
        if not mounted or (ro / "zarr.json").stat() is None or _writable(ro):
            pytest.skip("no read-only bind mount here")
        for args in (
            ["analyze", ro, "--workers", "2"],
            ["run", ROOT / "configs" / "small.toml", "--store", ro, "--quiet"],
        ):
            r, lines = _gkin(*args)
            assert r.returncode == 1 and lines == [f"gkin: error: store = {str(ro)!r}: Read-only file system ({ro})"], (
                r.stderr
            )
    finally:
        if mounted or _is_mount(ro):
            subprocess.run(["umount", str(ro)], capture_output=True)


def _writable(d) -> bool:
    try:
        (d / ".probe").write_bytes(b"")
        (d / ".probe").unlink()
        return True
    except OSError:
        return False


def _is_mount(p) -> bool:
    import os

    return os.path.ismount(p)


def test_every_error_of_gkin_is_in_the_one_hierarchy():
    """gkin.errors: every exception class gkin defines is an InputError (exit 2) or a
    SurroundingsError (exit 1), and keeps the built-in base code may catch it by."""
    import importlib
    import pkgutil

    import gkin
    from gkin.errors import GkinError, InputError, SurroundingsError

    found = {}
    for m in pkgutil.walk_packages(gkin.__path__, "gkin."):
        mod = importlib.import_module(m.name)
        for name, obj in vars(mod).items():
            if isinstance(obj, type) and issubclass(obj, BaseException) and obj.__module__ == m.name:
                found[f"{m.name}.{name}"] = obj
    outside = sorted(k for k, c in found.items() if not issubclass(c, GkinError))
    assert not outside, f"not a GkinError: {outside}"
    assert len(found) >= 15
    for k, c in found.items():
        if c in (GkinError, InputError, SurroundingsError):
            continue
        assert issubclass(c, InputError) != issubclass(c, SurroundingsError), k
        assert c.exit_code == (2 if issubclass(c, InputError) else 1), k
    assert issubclass(found["gkin.core.config.ConfigError"], ValueError)
    assert issubclass(found["gkin.store.lease.StoreBusy"], RuntimeError)
    assert issubclass(found["gkin.core.extras.MissingExtra"], ImportError)
