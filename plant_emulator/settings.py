"""Configuration fields with range and documentation (checked by ``tools/scenario.py``)."""

from __future__ import annotations

from dataclasses import field
from typing import Any


def setting(default: Any, doc: str, lo: float | None = None, hi: float | None = None,
            choices: tuple[str, ...] | None = None, length: int | None = None) -> Any:
    """Dataclass field with ``doc``, inclusive range [lo, hi], ``choices`` or fixed ``length``.

    Same metadata keys as ``controller.settings.setting``: the plant may not import the
    controller, and both are read by the one validator in ``tools/scenario.py``.
    """
    meta = {"doc": doc, "lo": lo, "hi": hi, "choices": choices, "length": length}
    if isinstance(default, (list, tuple)):
        return field(default_factory=lambda: tuple(default), metadata=meta)
    return field(default=default, metadata=meta)
