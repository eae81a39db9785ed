"""What gkin prints fits the terminal it prints to: at 80 columns no line is longer, and the
names a user passes back to gkin (an item's label for --only, an entry's path for
run.analysis()) are printed whole, on one line, never cut or folded."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

import gkin
from gkin import testing
from gkin.analysis import plugins as plugins_mod

ROOT = Path(__file__).resolve().parents[1]


def _gkin(*args, columns=80, check=True):
    env = {**os.environ, "COLUMNS": str(columns)}
    r = subprocess.run([sys.executable, "-m", "gkin.cli", *args], capture_output=True, text=True, env=env, cwd=ROOT)
    assert r.returncode == 0 or not check, r.stderr
    return r.stdout.splitlines()


def test_plugins_fits_80_columns_with_every_name_whole():
    lines = _gkin("plugins")
    assert max(len(ln) for ln in lines) <= 80, max(lines, key=len)
    for r in plugins_mod.registered(plugins_mod.manager()):
        assert any(f"│ {r.label} " in ln for ln in lines), r.label


@pytest.mark.slow
def test_show_entries_fits_80_columns_with_every_entry_whole(tmp_path):
    path, rid = testing.synthetic_store(tmp_path / "s.zarr", n_grains=60, n_frames=3)
    _gkin("analyze", path, check=False)  # (one fit of this small sample is undetermined: exit 1)
    lines = _gkin("show", path, "--run", rid, "--entries")
    assert max(len(ln) for ln in lines) <= 80, max(lines, key=len)
    entries = [e["path"] for e in gkin.open(path).run(rid).entries()]
    assert len(entries) > 20
    for p in entries:
        assert any(f"│ {p} " in ln for ln in lines), p
