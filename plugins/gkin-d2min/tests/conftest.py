"""The plugin package's tests see installed plugins (its own entry point): gkin's suite turns
entry points off for its own tests (GKIN_ENTRY_POINTS=0, tests/conftest.py)."""

import pytest


@pytest.fixture(autouse=True)
def entry_points_on(monkeypatch):
    monkeypatch.setenv("GKIN_ENTRY_POINTS", "1")
