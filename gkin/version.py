"""gkin's version (one place; the store records it with every run) and the commit of the code."""

from __future__ import annotations

import functools
import subprocess
from pathlib import Path

__version__ = "0.1.0"

NOT_A_CHECKOUT = "not a git checkout"


@functools.cache
def commit() -> str:
    """The git commit of the code running now, "<sha>-dirty" when tracked files differ from it,
    or ``NOT_A_CHECKOUT`` (an installed wheel, or git missing): what a run records beside
    ``__version__``, since many commits that change behaviour share one version."""
    root = Path(__file__).resolve().parent.parent

    def git(*args: str) -> str:
        r = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10)
        if r.returncode != 0:
            raise OSError(r.stderr.strip())
        return r.stdout.strip()

    try:
        if Path(git("rev-parse", "--show-toplevel")).resolve() != root:  # gkin inside another repository
            return NOT_A_CHECKOUT
        sha = git("rev-parse", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return NOT_A_CHECKOUT
    return f"{sha}-dirty" if dirty else sha
