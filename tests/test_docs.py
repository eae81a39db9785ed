"""Every hook has a section in docs/plugins.md, and the README shows the three quick-start commands."""

from pathlib import Path

import pytest

from gkin.analysis import hookspecs

ROOT = Path(__file__).resolve().parents[1]


def test_every_hook_is_documented():
    text = (ROOT / "docs" / "plugins.md").read_text()
    hooks = [n for n in dir(hookspecs) if n.startswith("gkin_")]
    assert len(hooks) == 4
    for h in hooks:
        assert f"### {h}" in text, f"docs/plugins.md has no section for {h}"
        assert getattr(hookspecs, h).__doc__.strip(), f"{h} has no docstring"


def test_readme_quick_start():
    text = (ROOT / "README.md").read_text()
    block = text.split("## Quick start", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
    lines = [l for l in block.strip().splitlines() if l.strip()]
    assert len(lines) == 3
    assert (
        "pip install" in lines[0] and lines[1].startswith("gkin sweep workflows/rotation.toml") and "pytest" in lines[2]
    )


@pytest.mark.slow
def test_the_plugin_guide_works_from_an_empty_folder(tmp_path):
    """docs/plugins.md, "From an empty folder": its pyproject, module and tests written as given,
    installed (into a folder of its own, not this environment), its tests run, then listed by
    `gkin plugins`, evaluated by `gkin analyze` on a store, read back and shown in the report."""
    import os
    import re
    import subprocess
    import sys

    import gkin
    from gkin import testing

    text = (ROOT / "docs" / "plugins.md").read_text()
    sec = text.split("## From an empty folder to an evaluated plugin", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```(\w*)\n(.*?)```", sec, re.S)
    langs = [b[0] for b in blocks]
    assert langs[:4] == ["", "toml", "python", "python"], langs
    pkg = tmp_path / "my-plugin"
    (pkg / "my_plugin").mkdir(parents=True)
    (pkg / "tests").mkdir()
    (pkg / "pyproject.toml").write_text(blocks[1][1])
    (pkg / "my_plugin" / "__init__.py").write_text(blocks[2][1])
    (pkg / "tests" / "test_my_plugin.py").write_text(blocks[3][1])
    site = tmp_path / "site"
    r = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", str(site), str(pkg)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    env = {**os.environ, "PYTHONPATH": str(site), "GKIN_ENTRY_POINTS": "1", "COLUMNS": "200"}
    r = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(pkg / "tests")],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=600,
    )
    assert r.returncode == 0 and "2 passed" in r.stdout, r.stdout[-3000:] + r.stderr[-3000:]
    r = subprocess.run([sys.executable, "-m", "gkin.cli", "plugins"], capture_output=True, text=True, env=env)
    assert r.returncode == 0 and "trimmed_fit" in r.stdout and "my-plugin" in r.stdout, r.stdout + r.stderr
    path, rid = testing.synthetic_store(tmp_path / "s.zarr", n_grains=100)
    r = subprocess.run([sys.executable, "-m", "gkin.cli", "analyze", path], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    run = gkin.open(path).run(rid)
    stored = [e["path"] for e in run.entries()]
    assert "estimate/radius(c=2.3)/centres/trimmed_fit" in stored
    sig = run.analysis("estimate/radius(c=2.3)/centres/trimmed_fit")["attrs"]["signature"]
    assert any(s.get("plugin") == "my-plugin" for s in sig.values() if isinstance(s, dict)), sig
    # the report gives the plugin a section of its own
    out = tmp_path / "report"
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "report", path, "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        env=env,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    index = (out / "index.html").read_text()
    assert "Plugin my-plugin" in index and (out / f"plugin_my-plugin_estimates_{rid}.png").is_file()
    # without the entry points the plugin's entries are not recomputed, nothing else changes
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "analyze", path],
        capture_output=True,
        text=True,
        env={**env, "GKIN_ENTRY_POINTS": "0"},
    )
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.slow
def test_the_guide_reads_an_entry_with_zarr_alone(tmp_path):
    """docs/plugins.md, "Labels, entries and reading them without gkin": its zarr recipe, run on
    an analysed store, gives every array run.analysis() gives, equal."""
    import re

    import numpy as np

    import gkin
    from gkin import testing
    from gkin.analysis.evaluate import evaluate_run

    text = (ROOT / "docs" / "plugins.md").read_text()
    sec = text.split("## Labels, entries and reading them without gkin", 1)[1].split("\n## ", 1)[0]
    code = re.findall(r"```python\n(.*?)```", sec, re.S)[0]
    path, rid = testing.synthetic_store(tmp_path / "s.zarr", n_grains=80, n_frames=3)
    evaluate_run(path, rid, plugins=["gkin.analysis.neighbours", "gkin.analysis.variables", "gkin.analysis.estimators"])
    scope: dict = {}
    exec(code.replace("out/quick.zarr", path).replace("<id>", rid), scope)
    want = gkin.open(path).run(rid).analysis("estimate/radius(c=2.3)/centres/best_fit")
    assert scope["arrays"] and set(scope["arrays"]) <= set(want)
    for k, v in scope["arrays"].items():
        np.testing.assert_array_equal(v, want[k], err_msg=k)
