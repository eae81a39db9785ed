"""gkin's errors: one hierarchy, mapped to exit statuses in one place (``gkin.cli.main``).

Every error gkin raises on purpose is a :class:`GkinError` whose message is one line for the
person at the terminal, naming what and where:

- :class:`InputError` (exit 2, nothing written): what was given is wrong — a key or value of a
  configuration or workflow, a path, a plugin, a frame index, a format;
- :class:`SurroundingsError` (exit 1): what is around the command is not as needed — a busy
  store, an unreachable scheduler, a missing optional package, a run whose physics did not get
  there (consolidation), an engine's own failure.

They keep the built-in bases they had (``ValueError``, ``RuntimeError``), so code that catches
those still does. Each module raises its own subclass (``gkin.core.config.ConfigError``,
``gkin.store.StoreError``, …); this module is the bottom layer, importable by all of them.
"""

from __future__ import annotations


class GkinError(Exception):
    """An error gkin raises on purpose; ``exit_code`` is the command's exit status."""

    exit_code = 1


class InputError(GkinError, ValueError):
    """What the user gave is wrong: exit 2, and nothing is written."""

    exit_code = 2


class SurroundingsError(GkinError, RuntimeError):
    """The surroundings are not as the command needs them: exit 1."""

    exit_code = 1
