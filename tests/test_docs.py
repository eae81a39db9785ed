"""Every hook has a section in docs/plugins.md, and the README shows the three quick-start commands."""

from pathlib import Path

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
    assert "pip install" in lines[0] and lines[1].startswith("gkin sweep workflows/rotation.toml") and "pytest" in lines[2]
