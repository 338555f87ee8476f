"""report.html of a campaign (placeholder until the plots are written)."""

from __future__ import annotations

from pathlib import Path


def write_report(out: Path, camp, records, rows, searches) -> Path:
    p = out / "report.html"
    p.write_text("<html><body>" + "".join(f"<p>{r['name']}: {r['verdict']}</p>" for r in records) + "</body></html>")
    return p
