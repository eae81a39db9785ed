"""The one-way data flow is enforced: import-linter's contracts in pyproject.toml (layers config →
engines → store → analysis → figures/report → runs/workflow/sweep → cli, function-level imports
included; engines never import the store, analyses or dask; analyses never an engine)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


LINT = str(Path(sys.executable).with_name("lint-imports"))


def _lint(cwd: Path, config: Path, env=None) -> subprocess.CompletedProcess:
    return subprocess.run([LINT, "--no-cache", "--config", str(config)], cwd=cwd, capture_output=True, text=True,
                          timeout=300, env=env)


def test_no_module_imports_upward():
    out = _lint(ROOT, ROOT / "pyproject.toml")
    assert out.returncode == 0, out.stdout + out.stderr
    assert "0 broken" in out.stdout


def test_the_contract_catches_a_function_level_upward_import(tmp_path):
    """The same contract on a copy of gkin with one upward import hidden in a function fails."""
    pkg = tmp_path / "src"
    shutil.copytree(ROOT / "gkin", pkg / "gkin", ignore=shutil.ignore_patterns("__pycache__"))
    store = pkg / "gkin" / "store" / "arrays.py"
    store.write_text(store.read_text() + "\n\ndef _sneaky():\n    from gkin.analysis import increment\n    return increment\n")
    cfg = tmp_path / "pyproject.toml"
    cfg.write_text((ROOT / "pyproject.toml").read_text())
    out = _lint(pkg, cfg, env={"PYTHONPATH": str(pkg), "PATH": str(Path(sys.executable).parent)})
    if "No module named" in out.stderr:
        pytest.fail(out.stderr)
    assert out.returncode != 0
    assert "gkin.store.arrays -> gkin.analysis" in out.stdout
