"""Every command's and every benchmark's --help renders cleanly: exit 0, a usage line, no
traceback, no unformatted argparse/typer template, and nothing run."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = ["run", "sweep", "analyze", "report", "export", "plugins", "show", "verify"]
BENCHMARKS = sorted(p.name for p in (ROOT / "benchmarks").glob("*.py"))


def _check(out: subprocess.CompletedProcess) -> str:
    text = out.stdout + out.stderr
    assert out.returncode == 0, text
    assert "usage" in text.lower(), text
    assert "Traceback" not in text and "%(" not in text and "{'" not in text, text
    assert '"benchmark"' not in text, "--help ran the benchmark"
    # a config section named in a help text is shown, not taken for rich markup ("overrides ()")
    assert "()" not in text and "overrides )" not in text, text
    return text


@pytest.mark.parametrize("cmd", [None, *COMMANDS], ids=["gkin", *COMMANDS])
def test_command_help(cmd):
    args = [sys.executable, "-m", "gkin.cli", *([cmd] if cmd else []), "--help"]
    text = _check(
        subprocess.run(
            args,
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=120,
            env={"COLUMNS": "100", "PATH": str(Path(sys.executable).parent)},
        )
    )
    if cmd:
        assert cmd in text


@pytest.mark.parametrize("script", BENCHMARKS, ids=BENCHMARKS)
def test_benchmark_help(script):
    _check(
        subprocess.run(
            [sys.executable, str(ROOT / "benchmarks" / script), "--help"],
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=120,
        )
    )


def test_every_command_is_one_line_of_the_list_at_80_columns():
    """`gkin --help` lists each command with a one-line summary that fits an 80-column terminal
    (docstrings' line breaks used to be kept, wrapping summaries mid-sentence)."""
    out = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "--help"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
        env={"COLUMNS": "80", "PATH": str(Path(sys.executable).parent)},
    )
    panel = out.stdout.split("Commands", 1)[1].split("╰", 1)[0]
    rows = [r.strip("│ ").strip() for r in panel.splitlines()[1:] if r.strip("│ ").strip()]
    assert sorted(r.split()[0] for r in rows) == sorted(COMMANDS), rows
    assert all(r.endswith(".") for r in rows), rows  # each summary is whole on its line
