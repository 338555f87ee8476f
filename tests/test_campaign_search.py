"""``[[search]]`` brackets a boundary known independently of the search.

The key is the firmware's wheel torque limit (0x6072), the criterion max|τ| ≤ 5.5 N·m. In the first
quarter second of the paper scenario the unlimited controller asks for more than 7 N·m (its initial
posture error), so the applied torque saturates at the limit: the criterion holds for every limit
≤ 5.5 and fails above, and the largest limit where it holds is 5.5 by the physics of saturation.
The bracket must contain 5.5, and direct ``wmr-hil bench`` runs at its two ends (outside the
campaign) must hold and fail the criterion.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

from tools.campaign.commands import run_campaign
from tools.campaign.file import parse_campaign

ROOT = Path(__file__).resolve().parent.parent
BOUNDARY = 5.5

CAMPAIGN = f"""
[campaign]
name = "torque-budget"
duration = 0.25

[[criterion]]
metric = "metrics.max_abs_torque_nm"
max = {BOUNDARY}

[[search]]
key = "firmware.max_torque_nm"
range = [2.0, 8.0]
find = "max"
tolerance = 2.0
"""


def _direct(limit: float, out: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "tools.cli", "bench", "--mode", "lockstep", "--duration", "0.25",
                             "--transport", "udp_multicast", "--quiet", "--out", str(out),
                             "--set", f"firmware.max_torque_nm={limit!r}"], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)


def test_search_brackets_the_saturation_boundary(tmp_path):
    camp = parse_campaign(tomllib.loads(CAMPAIGN))
    assert camp.cases == []  # a search alone: no grid point
    doc = run_campaign(camp, tmp_path, jobs=2, progress=False, report=False)
    (s,) = doc["searches"]
    good, bad = s["bracket"]
    assert good <= BOUNDARY < bad
    assert bad - good <= 2.0
    assert s["value"] == good and not s.get("failed") and not s.get("error")
    assert doc["exit_status"] == 0
    # independent check: direct bench runs at both ends of the bracket
    procs = {v: _direct(v, tmp_path / f"direct-{v}") for v in (good, bad)}
    peaks = {}
    for v, p in procs.items():
        assert p.wait(120) == 0
        peaks[v] = json.loads((tmp_path / f"direct-{v}" / "summary.json").read_text())["metrics"]["max_abs_torque_nm"]
    assert peaks[good] <= BOUNDARY < peaks[bad]
    # the search is reported in the JUnit file as one testcase
    assert 'name="search firmware.max_torque_nm (max)"' in (tmp_path / "junit.xml").read_text()
