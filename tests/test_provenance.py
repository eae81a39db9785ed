"""Which code made a run: `gkin --version` names the version and the commit, every run records
both (many behaviour-changing commits share one version), and code outside a git checkout says
so instead of guessing."""

import re
import shutil
import subprocess
import sys
from pathlib import Path

import gkin
from gkin import testing
from gkin.version import NOT_A_CHECKOUT, __version__, commit

ROOT = Path(__file__).resolve().parents[1]
SHA = r"[0-9a-f]{40}(-dirty)?"


def test_version_names_the_version_and_the_commit():
    r = subprocess.run([sys.executable, "-m", "gkin.cli", "--version"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    m = re.fullmatch(rf"gkin (\S+) \(({SHA}|{NOT_A_CHECKOUT})\)\n", r.stdout)
    assert m and m.group(1) == __version__, r.stdout
    if (ROOT / ".git").exists():  # this checkout: its HEAD
        head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True).stdout
        assert m.group(2).split("-")[0] == head.strip()


def test_code_outside_a_checkout_says_so(tmp_path):
    pkg = tmp_path / "copied"
    pkg.mkdir()
    shutil.copy(ROOT / "gkin" / "version.py", pkg / "version.py")
    code = f"import sys; sys.path.insert(0, {str(tmp_path)!r}); from copied.version import commit; print(commit())"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path)
    assert r.stdout.strip() == NOT_A_CHECKOUT, r.stdout + r.stderr


def test_every_run_records_the_commit(tmp_path):
    path, rid = testing.synthetic_store(tmp_path / "s.zarr", n_grains=60, n_frames=2)
    v = gkin.open(path).run(rid).attrs["versions"]
    assert v["gkin"] == __version__ and v["gkin_commit"] == commit()
    assert re.fullmatch(rf"{SHA}|{NOT_A_CHECKOUT}", v["gkin_commit"])


def test_the_report_says_when_by_which_code_and_from_which_store(tmp_path):
    path, _ = testing.synthetic_store(tmp_path / "s.zarr", n_grains=60, n_frames=2)
    out = tmp_path / "report"
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "report", path, "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 0, r.stderr
    footer = (out / "index.html").read_text().split("<footer", 1)[1]
    assert re.search(r"Made \d{4}-\d\d-\d\d \d\d:\d\d UTC by gkin", footer), footer
    assert f"gkin {__version__} ({commit()})" in footer and path in footer
