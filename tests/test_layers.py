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
    return subprocess.run(
        [LINT, "--no-cache", "--config", str(config)], cwd=cwd, capture_output=True, text=True, timeout=300, env=env
    )


def test_no_module_imports_upward():
    out = _lint(ROOT, ROOT / "pyproject.toml")
    assert out.returncode == 0, out.stdout + out.stderr
    assert "0 broken" in out.stdout


def test_the_contract_catches_a_function_level_upward_import(tmp_path):
    """The same contract on a copy of gkin with one upward import hidden in a function fails."""
    pkg = tmp_path / "src"
    shutil.copytree(ROOT / "gkin", pkg / "gkin", ignore=shutil.ignore_patterns("__pycache__"))
    store = pkg / "gkin" / "store" / "arrays.py"
    store.write_text(
        store.read_text() + "\n\ndef _sneaky():\n    from gkin.analysis import increment\n    return increment\n"
    )
    cfg = tmp_path / "pyproject.toml"
    cfg.write_text((ROOT / "pyproject.toml").read_text())
    out = _lint(pkg, cfg, env={"PYTHONPATH": str(pkg), "PATH": str(Path(sys.executable).parent)})
    if "No module named" in out.stderr:
        pytest.fail(out.stderr)
    assert out.returncode != 0
    assert "gkin.store.arrays -> gkin.analysis" in out.stdout


BLOCKED = ("zarr", "numcodecs", "dask", "distributed", "pluggy", "matplotlib", "typer")

_ENGINES_ALONE = r"""
import importlib.abc, sys
BLOCKED = set(sys.argv[1].split(","))

class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"{name} is not installed on this machine")

sys.meta_path.insert(0, Block())
import gkin, gkin.core.config
from gkin.engines.shared import backend
from gkin.engines.shared.biaxial import BiaxialTest
from gkin.engines.cd import ContactDynamics
from gkin.engines.dem import DEM
print("LOADED", ",".join(sorted({m.split(".")[0] for m in sys.modules} & BLOCKED)))
try:
    gkin.open
except ImportError as e:
    print("OPEN", e)
"""


def test_the_engines_import_without_the_store_or_the_scheduler():
    """A machine that only steps grains (the GPU kit, benchmarks/gpu/: taichi, numpy, scipy and
    nothing else) imports gkin, its configuration and both engines: none of them pulls in zarr,
    dask, pluggy, matplotlib or typer; only ``gkin.open`` (the store) asks for zarr, when used."""
    out = subprocess.run(
        [sys.executable, "-c", _ENGINES_ALONE, ",".join(BLOCKED)], capture_output=True, text=True, timeout=300, cwd=ROOT
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert "LOADED \n" in out.stdout, out.stdout
    assert "OPEN zarr" in out.stdout and "not installed" in out.stdout, out.stdout
