"""The benchmarks page keeps what a partial run did not measure, each section with the date it was
measured, and its head names the carried sections by those dates (benchmarks/write_page.py)."""

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

import write_page  # noqa: E402

HEAD = "Carried over: the latest run of each benchmark on host H, by the command named in its section"
CARRIED = f"""{HEAD}

## controller — old title

<!-- measured 2026-01-01 10:00 UTC -->
`python benchmarks/controller_benchmarks.py`

| figure | value | reference | ratio |
|---|---|---|---|
| old controller figure | 1 | — | — |

## bus — old title

<!-- measured 2026-01-02 11:00 UTC -->
`python benchmarks/bus_benchmarks.py`

| figure | value | reference | ratio |
|---|---|---|---|
| old bus figure | 2 | — | — |

## plant — old title

<!-- measured 2026-01-01 10:00 UTC -->
`python benchmarks/plant_benchmarks.py`

| figure | value | reference | ratio |
|---|---|---|---|
| old plant figure | 3 | — | — |
"""


def _carried_line(page: str) -> str:
    return next(line for line in page.splitlines() if line.startswith("Carried over"))


def test_the_head_names_only_the_carried_sections_each_by_its_own_date(tmp_path):
    path = tmp_path / "carried.md"
    path.write_text(CARRIED)
    page = write_page.page({"bus": {"x": 7}}, write_page.carried_sections(path), "make benchmarks",
                           "2026-02-03 12:00 UTC")
    assert _carried_line(page) == (f"{HEAD}: 2026-01-01 10:00 UTC for controller and plant; not rerun since.")
    assert "old bus figure" not in page and "old controller figure" in page and "old plant figure" in page
    assert "<!-- measured 2026-02-03 12:00 UTC -->" in page   # the fresh section carries this run's date


def test_update_carried_replaces_the_fresh_sections_and_a_later_page_dates_them(tmp_path):
    path, report, out = tmp_path / "carried.md", tmp_path / "bus.json", tmp_path / "page.md"
    path.write_text(CARRIED)
    report.write_text(json.dumps({"x": 7}))
    assert write_page.main([str(report), "--out", str(out), "--carried", str(path), "--update-carried",
                            "--date", "2026-02-03 12:00 UTC"]) == 0
    carried = path.read_text()
    assert carried.startswith(HEAD + "\n") and "old bus figure" not in carried and "old plant figure" in carried
    assert write_page.main(["--out", str(out), "--carried", str(path)]) == 0
    assert _carried_line(out.read_text()) == (f"{HEAD}: 2026-01-01 10:00 UTC for controller and plant; "
                                              "2026-02-03 12:00 UTC for bus; not rerun since.")


def test_without_update_carried_the_carried_file_is_left_as_it_was(tmp_path):
    path, report = tmp_path / "carried.md", tmp_path / "bus.json"
    path.write_text(CARRIED)
    report.write_text(json.dumps({"x": 7}))
    assert write_page.main([str(report), "--out", str(tmp_path / "page.md"), "--carried", str(path)]) == 0
    assert path.read_text() == CARRIED
