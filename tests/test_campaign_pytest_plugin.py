"""The ``hil`` fixture of the pytest plugin, loaded through its ``pytest11`` entry point, under xdist.

An inner pytest run in a bare folder (so nothing of this repository's conftest helps) collects
three acceptance tests written the way a user would: two that run cases in two xdist workers at
once, one of them expecting the drive fault it injects, and one with a bad key, which must fail
naming the key without running anything.
"""

from __future__ import annotations

import subprocess
import sys
from importlib import metadata

import pytest

ACCEPTANCE = '''
def test_torque_limit_holds(hil):
    s = hil("firmware.max_torque_nm=3.0", duration=0.25)
    assert not s.faulted
    assert s["metrics"]["max_abs_torque_nm"] <= 3.0 + 1e-3
    assert (s.dir / "run.mcap").exists()


def test_drive_fault_trips(hil):
    s = hil("injection.drive_fault_node=2", "injection.drive_fault_time_s=0.1", duration=0.25)
    assert s.faulted
    assert "drive 2" in s["firmware"]["cause"]


def test_bad_key(hil):
    hil("firmware.no_such_key=1", duration=0.25)
'''


def test_hil_fixture_under_xdist(tmp_path):
    eps = [e for e in metadata.entry_points(group="pytest11") if e.value == "tools.campaign.pytest_plugin"]
    assert eps, "entry point pytest11 not installed: pip install -e ."
    pytest.importorskip("xdist")
    (tmp_path / "test_acceptance.py").write_text(ACCEPTANCE)
    res = subprocess.run([sys.executable, "-m", "pytest", "-v", "-n", "2", "-p", "no:cacheprovider", "-rA",
                          "test_acceptance.py"], cwd=tmp_path, capture_output=True, text=True, timeout=180)
    out = res.stdout
    assert "1 failed, 2 passed" in out, out + res.stderr
    assert "FAILED test_acceptance.py::test_bad_key" in out
    assert "firmware.no_such_key" in out
    workers = {w for w in ("gw0", "gw1") if f"[{w}]" in out}
    assert workers == {"gw0", "gw1"}, out
