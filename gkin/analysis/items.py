"""The small frozen dataclasses that plugins register through the hooks."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable


@dataclass(frozen=True)
class RunAnalysis:
    """A whole-run analysis: ``compute(run)`` returns ``{array name: (dimension names, array)}``."""

    name: str
    compute: Callable[..., dict]
    version: str = "1"
    params: dict[str, Any] = field(default_factory=dict)
    doc: str = ""
