"""Declaring configuration fields with their allowed range and documentation.

Ranges live in dataclass field metadata so that one validator (``tools/scenario.py``) can check
every configuration dataclass of the project and name the field and range on failure.
"""

from __future__ import annotations

from dataclasses import field
from typing import Any


def setting(default: Any, doc: str, lo: float | None = None, hi: float | None = None,
            choices: tuple[str, ...] | None = None, length: int | None = None) -> Any:
    """A dataclass field carrying ``doc``, an inclusive range [lo, hi] or allowed ``choices``.

    ``length`` marks a fixed-length sequence of numbers, each checked against the range.
    """
    meta = {"doc": doc, "lo": lo, "hi": hi, "choices": choices, "length": length}
    if isinstance(default, (list, tuple)):
        return field(default_factory=lambda: tuple(default), metadata=meta)
    return field(default=default, metadata=meta)
