"""Printing and saving a benchmark report (shared by the benchmark scripts)."""

from __future__ import annotations

import json
from pathlib import Path


def emit(report: dict, json_path: str | None) -> None:
    """Print ``report`` as JSON and, with ``json_path``, write it there too."""
    text = json.dumps(report, indent=2)
    print(text)
    if json_path:
        Path(json_path).write_text(text, encoding="utf-8")
