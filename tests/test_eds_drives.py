"""The drives users have: the plant emulates the drive an EDS describes (tests/data/eds), the
firmware brings it up with it, ``wmr-hil eds check`` judges it.

In process: what an EDS lacks the emulated drive lacks (SDO abort 0x06020000, no stamp, no vendor
watchdog), its PDOs are the EDS's, a mapping the master writes is checked as the standard says.
End to end (two processes over udp_multicast, hop limit 0, lockstep, short runs): the paper
scenario tracks the same path with each drive as with ours (within the drives' quantisation), the
summary names the features that were off, and faults give the verdicts they give with ours —
except where the drive lacks what the fault path needs, named here.
"""

from __future__ import annotations

import json
import struct
import subprocess
import sys
from pathlib import Path

import pytest
from canopen.sdo import SdoAbortedError

from bus.canopen_link import network_on
from bus.cia301 import NMT_START
from bus.codecs import codecs_from_od
from bus.object_dictionary import EDS_PATH, EdsError, load_od
from plant_emulator.drive import EmulatedDrive
from tools.bench.eds import check_eds, drivable

ROOT = Path(__file__).resolve().parents[1]
EDS_DIR = ROOT / "tests" / "data" / "eds"
DRIVABLE = sorted(p.name for p in EDS_DIR.glob("*.eds") if "without_cst" not in p.name)
PUBLIC = EDS_DIR / "cia402_slave_without_cst_from_ros2_canopen.eds"
OURS = str(EDS_PATH)


def make_drive(eds: Path | str) -> tuple[EmulatedDrive, list]:
    frames: list = []
    od = load_od(1, eds)
    drive = EmulatedDrive(1, codecs_from_od(od, (1,), strict=False), network_on(None),
                          lambda i, d: frames.append((i, bytes(d))), lambda k, t: None, eds)
    drive.boot(0)
    drive.on_nmt(NMT_START, 0)
    return drive, frames


# ----------------------------------------------------------------------------- the files
def test_there_are_three_drivable_layouts_and_a_public_one():
    assert len(DRIVABLE) >= 3
    assert PUBLIC.is_file()
    assert "Apache" in (EDS_DIR / "README.md").read_text()


@pytest.mark.parametrize("name", DRIVABLE)
def test_eds_check_finds_each_drivable(name):
    findings = check_eds(str(EDS_DIR / name))
    assert drivable(findings), [f.line() for f in findings]
    lacks = {f.text.split(":")[0] for f in findings if f.level == "lacks"}
    assert "sample_stamp" in lacks  # none of them has the emulation's 0x2001


def test_eds_check_ours_lacks_nothing():
    findings = check_eds(OURS)
    assert drivable(findings) and not [f for f in findings if f.level in ("lacks", "FAIL")]


def test_eds_check_the_public_slave_is_not_drivable_and_says_why():
    text = "\n".join(f.line() for f in check_eds(str(PUBLIC)))
    assert "cyclic synchronous torque" in text and "not supported" in text
    assert "0x6071 missing" in text and "0x6064 missing" in text


def _broken(tmp_path: Path, old: str, new: str) -> str:
    text = EDS_PATH.read_text()
    assert old in text
    path = tmp_path / "broken.eds"
    path.write_text(text.replace(old, new, 1))
    return str(path)


@pytest.mark.parametrize("old,new,says", [
    ("DefaultValue=0x00020192", "DefaultValue=0x00020191", "not a CiA 402 drive"),
    ("DefaultValue=0x00000208", "DefaultValue=0x00000008", "not supported"),
    ("DefaultValue=0x60710010", "DefaultValue=0x60770010", "0x6071 missing"),
])
def test_eds_check_refuses_broken_ones(tmp_path, old, new, says):
    path = _broken(tmp_path, old, new)
    findings = check_eds(path)
    assert not drivable(findings)
    assert any(f.level == "FAIL" and says in f.text for f in findings)


def test_eds_check_command_one_line_per_finding_and_exit_status(tmp_path):
    garbage = tmp_path / "garbage.eds"
    garbage.write_text("this is not an EDS\n[[[\n")
    for path, status in ((OURS, 0), (str(PUBLIC), 1), (str(garbage), 1), (str(tmp_path / "none.eds"), 1)):
        run = subprocess.run([sys.executable, "-m", "tools.cli", "eds", "check", path], cwd=ROOT,
                             capture_output=True, text=True, timeout=60)
        assert run.returncode == status, run.stdout + run.stderr
        assert "Traceback" not in run.stderr
        assert run.stdout.strip().splitlines()[-1].startswith("drivable: " + ("yes" if status == 0 else "no"))


def test_a_broken_eds_is_one_line_error(tmp_path):
    garbage = tmp_path / "garbage.eds"
    garbage.write_text("[1000]\nDataType=zzz\n")
    with pytest.raises(EdsError) as err:
        load_od(1, garbage)
    assert "\n" not in str(err.value) and "garbage.eds" in str(err.value)


# ----------------------------------------------------------------------------- the emulated drive
@pytest.mark.parametrize("name", DRIVABLE)
def test_what_the_eds_lacks_the_drive_lacks(name):
    drive, _ = make_drive(EDS_DIR / name)
    for index in (0x2001, 0x2002, 0x2003, 0x2010):
        with pytest.raises(SdoAbortedError) as err:
            drive.node.get_data(index, 0)
        assert err.value.code == 0x06020000  # object does not exist
    assert drive.rpdo_watchdog_cycles == 0 and drive.sync_window_ns == 0
    od = load_od(1, EDS_DIR / name)
    assert drive.rated_torque_mnm == od[0x6076].default
    assert drive.increments == od[0x608F][1].default


def test_the_tpdos_are_the_eds_ones_without_a_stamp():
    drive, _ = make_drive(EDS_DIR / "tpdo1_status_position_tpdo2_velocity_torque.eds")
    assert drive.consumer_ms == 0  # no 0x1016: no master-heartbeat consumer
    sent = drive.due_tpdos(1000, 0x1234, 1)
    assert [(n, cob) for n, cob, _ in sent] == [(1, 0x181), (2, 0x281)]
    sw, pos = struct.unpack("<Hi", sent[0][2])
    assert pos == 1000 and sw == drive.statusword()
    _velocity, torque = struct.unpack("<ih", sent[1][2])
    assert torque == drive.applied_permille


def test_ours_keeps_its_stamp():
    drive, _ = make_drive(EDS_PATH)
    (_, _, data), = drive.due_tpdos(7, 0x1234, 1)
    assert struct.unpack("<HiH", data)[1:] == (7, 0x1234)


def test_mapping_writes_are_checked_and_taken_at_nmt_start():
    drive, _ = make_drive(EDS_DIR / "rpdo1_torque_controlword_tpdo1_position_status.eds")
    with pytest.raises(SdoAbortedError) as err:  # 0x2001 is not in this drive
        drive.node.set_data(0x1A00, 1, (0x20010010).to_bytes(4, "little"))
    assert err.value.code == 0x06020000
    # the master remaps TPDO1 to statusword + position (PDO invalid while it writes, CiA 301)
    drive.on_nmt(0x80, 0)  # PRE-OPERATIONAL
    drive.node.set_data(0x1800, 1, (0x80000181).to_bytes(4, "little"))
    drive.node.set_data(0x1A00, 0, bytes((0,)))
    drive.node.set_data(0x1A00, 1, (0x60410010).to_bytes(4, "little"))
    drive.node.set_data(0x1A00, 2, (0x60640020).to_bytes(4, "little"))
    drive.node.set_data(0x1A00, 0, bytes((2,)))
    drive.node.set_data(0x1800, 1, (0x181).to_bytes(4, "little"))
    drive.on_nmt(NMT_START, 0)
    (_, _, data), = drive.due_tpdos(55, 0, 1)
    assert struct.unpack("<Hi", data) == (drive.statusword(), 55)


# ----------------------------------------------------------------------------- end to end
def bench(tmp_path: Path, eds: str, *overrides: str, duration: float = 1.0) -> dict:
    out = tmp_path / f"run-{abs(hash((eds, overrides)))}"
    args = [sys.executable, "-m", "tools.cli", "bench", "--transport", "udp_multicast", "--mode", "lockstep",
            "--duration", str(duration), "--quiet", "--out", str(out), "--json", str(out / "s.json"),
            "--eds", eds, "--set", "firmware.rated_torque_mnm=0"]
    for o in overrides:
        args += ["--set", o]
    run = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert "Traceback" not in run.stderr, run.stderr
    return json.loads((out / "s.json").read_text())


_OURS: dict = {}


def ours(tmp_path: Path, key: str, *overrides: str, duration: float = 1.0) -> dict:
    if key not in _OURS:
        _OURS[key] = bench(tmp_path, OURS, *overrides, duration=duration)
    return _OURS[key]


@pytest.mark.parametrize("name", DRIVABLE)
def test_paper_scenario_tracks_the_same_path_with_each_drive(tmp_path, name):
    mine = bench(tmp_path, str(EDS_DIR / name))
    base = ours(tmp_path, "paper")
    assert mine["firmware"]["exit_status"] == 0 and mine["firmware"]["mode"] != "FAULT", mine["firmware"]
    m, b = mine["metrics"], base["metrics"]
    # the same path within the drives' quantisation (torque ‰ of another rated torque, other encoders)
    assert abs(m["final_error_norm"] - b["final_error_norm"]) < 0.02
    assert abs(m["rms_error_tail"] - b["rms_error_tail"]) < 0.02
    features = mine["firmware"]["drive_features"]
    assert features["sample_stamp"].startswith("off: the EDS has no 0x2001")
    assert features["rpdo_watchdog"].startswith("off") and features["sync_watchdog"].startswith("off")
    assert mine["plant"]["drive_features"] == features
    assert base["firmware"]["drive_features"]["sample_stamp"] == "on"


FAULTS = {  # name: (overrides, trajectory time)
    "drive_fault": (("injection.drive_fault_node=1", "injection.drive_fault_time_s=0.2"), 0.6),
    "missing_tpdo": (("injection.stop_tpdo_node=1", "injection.stop_tpdo_time_s=0.2"), 0.6),
    # in lockstep a heartbeat is lost when it is late (450 ms) on the clock *and* in bench time: a run
    # faster than real time needs more than 0.45 s of trajectory after the stop; 6 s leave room at 10x
    "drive_heartbeat_lost": (("injection.stop_heartbeat_node=2", "injection.stop_heartbeat_time_s=0.1"), 6.0),
    "stale_tpdo": (("injection.repeat_tpdo_node=1", "injection.repeat_tpdo_time_s=0.2"), 0.6),
}
# where a drive lacks what the fault path needs, the verdict differs, and this is why
NEEDS = {"stale_tpdo": "sample_stamp"}  # a repeated TPDO is seen only by its repeated 0x2001 stamp


def verdict(summary: dict) -> str:
    fw = summary["firmware"]
    return "FAULT" if fw.get("mode") == "FAULT" or fw["exit_status"] else "complete"


@pytest.mark.parametrize("fault", sorted(FAULTS))
@pytest.mark.parametrize("name", DRIVABLE)
def test_faults_give_the_same_verdict_as_with_ours(tmp_path, name, fault):
    overrides, duration = FAULTS[fault]
    mine = bench(tmp_path, str(EDS_DIR / name), *overrides, duration=duration)
    base = ours(tmp_path, fault, *overrides, duration=duration)
    assert verdict(base) == "FAULT", base["firmware"]
    needed = NEEDS.get(fault)
    if needed and mine["firmware"]["drive_features"][needed] != "on":
        # the drive lacks what the fault path needs: the firmware cannot see this fault, and says why
        assert verdict(mine) == "complete", mine["firmware"]
        assert mine["firmware"]["drive_features"][needed].startswith("off")
    else:
        assert verdict(mine) == "FAULT", mine["firmware"]


# ----------------------------------------------------------------------------- campaigns
def test_a_campaign_takes_the_drive_as_an_axis():
    import argparse
    import tomllib

    from tools.bench.firmware import with_firmware_args
    from tools.campaign.file import parse_campaign

    files = [f"tests/data/eds/{n}" for n in DRIVABLE[:2]]
    doc = tomllib.loads(f"""
[campaign]
name = "drives"
mode = "lockstep"
duration = 0.5

[[axis]]
key = "plant.eds"
values = {json.dumps(files)}

[[case]]
name = "drive fault"
set = {{ "injection.drive_fault_node" = 1, "injection.drive_fault_time_s" = 0.1, "plant.eds" = "{files[0]}" }}
expect = "fault"
""")
    import os

    cwd = os.getcwd()
    os.chdir(ROOT)  # the paths are the project's, as the bench's processes see them
    try:
        camp = parse_campaign(doc, ROOT)
    finally:
        os.chdir(cwd)
    grid = [c for c in camp.cases if c.kind == "grid"]
    assert sorted(c.scenario.plant.eds for c in grid) == sorted(files)
    assert len({c.case_id for c in camp.cases}) == 3  # the drive is part of what a case is
    for c in grid:  # one key for both sides: the firmware brings up the drive the plant emulates
        args = argparse.Namespace(mode=None, rate=None, duration=None)
        assert with_firmware_args(c.scenario, args).firmware.eds == c.scenario.plant.eds
        assert f'plant.eds="{c.scenario.plant.eds}"' in " ".join(c.bench_args(camp))


def test_plant_eds_alone_sets_both_sides(tmp_path):
    name = DRIVABLE[0]
    out = tmp_path / "run"
    run = subprocess.run([sys.executable, "-m", "tools.cli", "bench", "--transport", "udp_multicast", "--duration",
                          "0.3", "--quiet", "--out", str(out), "--json", str(out / "s.json"),
                          "--set", f'plant.eds="tests/data/eds/{name}"'], cwd=ROOT, capture_output=True, text=True,
                         timeout=120)
    assert "Traceback" not in run.stderr, run.stderr
    s = json.loads((out / "s.json").read_text())
    assert s["firmware"]["exit_status"] == 0, s["firmware"]
    assert s["firmware"]["eds"].endswith(name) and s["plant"]["eds"].endswith(name)


def test_a_missing_eds_is_named_before_anything_runs(tmp_path):
    run = subprocess.run([sys.executable, "-m", "tools.cli", "bench", "--transport", "udp_multicast", "--duration",
                          "0.3", "--quiet", "--out", str(tmp_path), "--eds", str(tmp_path / "none.eds")], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert run.returncode != 0 and "Traceback" not in run.stderr
    assert "plant.eds" in run.stderr and "no such file" in run.stderr
