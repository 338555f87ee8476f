"""The firmware's MAVLink link, seen from a pymavlink ground station (mavutil, udpin)."""

import math
import random
import socket
import time
import uuid
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav2

from tools.bench.launch import Pair

# the tests share one vehicle, and the last one counts what the earlier ones sent it: under
# pytest-xdist they all run on one worker, in this order (``--dist loadgroup``, as ``make test`` runs)
pytestmark = pytest.mark.xdist_group("mavlink-vehicle")


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Vehicle:
    """Plant + firmware processes with MAVLink on, and a ground station listening for them."""

    def __init__(self, tmp: Path, *overrides: str) -> None:
        run_id = f"mav-{uuid.uuid4()}"
        self.port = free_udp_port()
        self.gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.port}", source_system=255)
        sets = ["firmware.mavlink=true", "firmware.require_arm=true", f"firmware.mavlink_port={self.port}", *overrides]
        self.pair = Pair(None, mode="lockstep", duration=30, rate=1000, overrides=sets, run_id=run_id)
        self.pair.start()
        self.fw = self.pair.firmware
        self.first = self.recv("HEARTBEAT", 15)

    def recv(self, kind, timeout=5.0, cond=lambda m: True):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = self.gcs.recv_match(type=kind, blocking=True, timeout=max(0.01, end - time.monotonic()))
            if m is not None and cond(m):
                return m
        raise AssertionError(f"no {kind} within {timeout} s")

    def command(self, cmd, p1=0.0):
        self.gcs.mav.command_long_send(1, 1, cmd, 0, p1, 0, 0, 0, 0, 0, 0)
        return self.recv("COMMAND_ACK", 5, lambda m: m.command == cmd).result

    def param_set(self, name, value, ptype=mav2.MAV_PARAM_TYPE_REAL32):
        self.gcs.mav.param_set_send(1, 1, name.encode(), value, ptype)
        return self.recv("PARAM_VALUE", 5, lambda m: m.param_id == name).param_value

    def close(self) -> dict:
        try:
            return self.pair.stop().firmware  # never leaves a process behind, whatever failed
        finally:
            self.gcs.close()


@pytest.fixture(scope="module")
def vehicle(tmp_path_factory):
    v = Vehicle(tmp_path_factory.mktemp("mav"))
    yield v
    v.close()


def test_heartbeat_contents_and_rate(vehicle):
    hb = vehicle.first
    assert hb.type == mav2.MAV_TYPE_GROUND_ROVER and hb.autopilot == mav2.MAV_AUTOPILOT_GENERIC
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    hb = vehicle.recv("HEARTBEAT", 5, lambda m: m.system_status == mav2.MAV_STATE_STANDBY)
    assert hb.custom_mode == 1 and hb.base_mode & mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED   # READY, waiting to arm
    assert not hb.base_mode & mav2.MAV_MODE_FLAG_SAFETY_ARMED
    for _ in range(2):   # they keep coming (their rate: test_heartbeat_rate_on_the_links_clock)
        assert vehicle.recv("HEARTBEAT", 10) is not None
    assert vehicle.recv("SYS_STATUS", 5) is not None


def test_heartbeat_rate_on_the_links_clock():
    """1 Hz heartbeat and the configured telemetry rate, counted on a lockstep clock: the link in
    process, serviced every 10 ms of its own time for 10 s, sends exactly 10 heartbeats."""
    from firmware_sim.mavlink_link import MavlinkLink, VehicleState

    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.setblocking(False)
    state = VehicleState("READY", False, (0.0, 0.0, 0.0), (0.0, 0.0), (0.0, 0.0, 0.0), (5.0, 5.0, 5.0),
                         (0.0, 0.0), None)
    link = MavlinkLink("127.0.0.1", gcs.getsockname()[1], False, 1, 1, 10.0, [], lambda: state,
                       lambda cmd, p1: 0, lambda level, text: None)
    try:
        parser, kinds, received = mav2.MAVLink(None), [], 0
        for k in range(1000):
            link.service(k * 10_000_000)
            while received < link.counters["tx"]:   # drain as it goes: the socket buffer is small
                kinds += [m.get_type() for m in parser.parse_buffer(gcs.recv(4096)) or []]
                received += 1
    finally:
        link.sock.close()
        gcs.close()
    assert kinds.count("HEARTBEAT") == 10


def test_full_parameter_download(vehicle):
    vehicle.gcs.mav.param_request_list_send(1, 1)
    seen, count = {}, None
    end = time.monotonic() + 10
    while (count is None or len(seen) < count) and time.monotonic() < end:
        m = vehicle.gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=1)
        if m is not None:
            count = m.param_count
            seen[m.param_index] = (m.param_id, m.param_value)
    assert count == 24 and sorted(seen) == list(range(count))     # no gaps
    names = {name for name, _ in seen.values()}
    assert {"CTL_K4", "CTL_K5", "CTL_LAMBDA1", "CTL_L1", "FW_MISS_LIMIT"} <= names
    assert dict(seen.values())["CTL_LAMBDA1"] == 20.0
    vehicle.gcs.mav.param_request_read_send(1, 1, b"", 3)                # by index
    m = vehicle.recv("PARAM_VALUE", 5, lambda m: m.param_index == 3)
    assert (m.param_id, m.param_value) == seen[3]


def test_param_set_accepted_and_read_back(vehicle):
    assert vehicle.param_set("CTL_K4", 7.0) == 7.0
    vehicle.gcs.mav.param_request_read_send(1, 1, b"CTL_K4", -1)
    assert vehicle.recv("PARAM_VALUE", 5, lambda m: m.param_id == "CTL_K4").param_value == 7.0
    assert vehicle.param_set("FW_MISS_LIMIT", 5, mav2.MAV_PARAM_TYPE_INT32) == 5


@pytest.mark.parametrize("name, value, ptype, why", [
    ("CTL_K4", -1.0, mav2.MAV_PARAM_TYPE_REAL32, "outside"),
    ("CTL_K4", 3.0, mav2.MAV_PARAM_TYPE_INT32, "type"),
    ("CTL_KMIN1", 100.0, mav2.MAV_PARAM_TYPE_REAL32, "exceed k_max"),  # cross-field rule
    ("FW_MISS_LIMIT", 2.5, mav2.MAV_PARAM_TYPE_INT32, "not an integer"),
])
def test_param_set_refused_keeps_the_value(vehicle, name, value, ptype, why):
    vehicle.gcs.mav.param_request_read_send(1, 1, name.encode(), -1)
    before = vehicle.recv("PARAM_VALUE", 5, lambda m: m.param_id == name).param_value
    assert vehicle.param_set(name, value, ptype) == before
    text = vehicle.recv("STATUSTEXT", 5, lambda m: name in m.text)
    assert "refused" in text.text and why in text.text


def test_unknown_command_is_unsupported(vehicle):
    assert vehicle.command(mav2.MAV_CMD_DO_SET_SERVO, 1) == mav2.MAV_RESULT_UNSUPPORTED
    assert vehicle.command(mav2.MAV_CMD_MISSION_START) == mav2.MAV_RESULT_DENIED   # not armed yet


def test_fuzzed_datagrams_are_survived(vehicle):
    target = next(iter(vehicle.gcs.clients))   # the firmware's address, as the udpin server saw it
    rng = random.Random(5)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for _ in range(300):
            s.sendto(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 80))), target)
        s.sendto(b"\xfd\x09\x00\x00", target)                              # a truncated MAVLink 2 header
    # a burst beyond the socket buffer drops datagrams, as on a real vehicle: like a ground station,
    # retry the request; the link must answer once the burst is through
    for _ in range(5):
        vehicle.gcs.mav.param_request_read_send(1, 1, b"CTL_K5", -1)
        try:
            assert vehicle.recv("PARAM_VALUE", 1, lambda m: m.param_id == "CTL_K5").param_value == 5.0
            break
        except AssertionError:
            continue
    else:
        raise AssertionError("the link did not answer after the fuzz burst")


def _dev(msg):
    """A message the ground station's dialect does not know, decoded with MAVLink's development dialect."""
    from pymavlink.dialects.v20 import development

    return development.MAVLink(None).decode(bytearray(msg.get_msgbuf()))


def test_state_names_as_standard_modes(vehicle):
    """AVAILABLE_MODES names the six safety states; CURRENT_MODE says which is in force (READY here)."""
    vehicle.gcs.mav.command_long_send(1, 1, mav2.MAV_CMD_REQUEST_MESSAGE, 0, 435, 0, 0, 0, 0, 0, 0)
    modes = {}
    end = time.monotonic() + 5
    while len(modes) < 6 and time.monotonic() < end:
        m = vehicle.gcs.recv_match(blocking=True, timeout=0.5)
        if m is not None and m.get_msgId() == 435:
            d = _dev(m)
            modes[d.mode_index] = (d.mode_name.rstrip("\x00") if isinstance(d.mode_name, str) else d.mode_name,
                                   d.custom_mode, d.number_modes)
    assert [modes[i][0] for i in sorted(modes)] == ["INIT", "READY", "RUNNING", "STOPPING", "STOPPED", "FAULT"]
    assert all(n == 6 for _, _, n in modes.values())
    assert [c for _, c, _ in modes.values()] == list(range(6))        # = HEARTBEAT.custom_mode
    current = None
    end = time.monotonic() + 5
    while time.monotonic() < end:  # CURRENT_MODE goes out just before each HEARTBEAT: the two agree
        m = vehicle.gcs.recv_match(type=["CURRENT_MODE", "HEARTBEAT"], blocking=True, timeout=0.5)
        if m is not None and m.get_type() == "CURRENT_MODE":
            current = _dev(m).custom_mode
        elif m is not None and current is not None:
            assert m.custom_mode == current
            break
    else:
        raise AssertionError("no CURRENT_MODE + HEARTBEAT within 5 s")


def test_ftp_is_refused_at_once(vehicle):
    """pymavlink's own FTP client (MAVProxy's, moved into pymavlink) gets a NAK, not a timeout."""
    from pymavlink.mavftp import MAVFTP, FtpError

    ftp = MAVFTP(vehicle.gcs, 1, 1)
    t0 = time.monotonic()
    ftp.cmd_get(["@PARAM/param.pck"], callback=lambda fh: None)
    ret = ftp.process_ftp_reply("OpenFileRO", timeout=5)
    assert ret.error_code == FtpError.UnknownCommand
    assert time.monotonic() - t0 < 4   # the answer, not the client's 5 s timeout, ended the wait


def test_arm_start_run_then_locked_param_and_disarm(vehicle):
    assert vehicle.command(mav2.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav2.MAV_RESULT_ACCEPTED
    assert vehicle.command(mav2.MAV_CMD_MISSION_START) == mav2.MAV_RESULT_ACCEPTED
    hb = vehicle.recv("HEARTBEAT", 5, lambda m: m.system_status == mav2.MAV_STATE_ACTIVE)
    assert hb.base_mode & mav2.MAV_MODE_FLAG_SAFETY_ARMED and hb.custom_mode == 2
    # the controller's e1 while RUNNING: how large depends on how long the robot drifted under the
    # paper's disturbance with zero torque while the vehicle waited for arm (the earlier tests' time)
    e1 = vehicle.recv("NAMED_VALUE_FLOAT", 5, lambda m: m.name == "e1")
    assert math.isfinite(e1.value) and e1.value != 0.0
    pos = vehicle.recv("LOCAL_POSITION_NED", 5)
    assert abs(pos.x) < 5 and abs(pos.y) < 5
    vehicle.gcs.mav.param_request_read_send(1, 1, b"CTL_L1", -1)
    before = vehicle.recv("PARAM_VALUE", 5, lambda m: m.param_id == "CTL_L1").param_value
    assert vehicle.param_set("CTL_L1", 80.0) == before == 50.0
    assert "cannot change while RUNNING" in vehicle.recv("STATUSTEXT", 5, lambda m: "CTL_L1" in m.text).text
    assert vehicle.command(mav2.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mav2.MAV_RESULT_ACCEPTED
    vehicle.fw.wait(30)
    summary = vehicle.close()
    assert summary["mode"] == "STOPPED" and summary["cause"] is None
    m = summary["mavlink"]
    assert m["bad_data"] >= 1 and m["accepted_sets"] == 2 and m["refused_sets"] >= 5 and m["unsupported"] == 1


def test_reset_from_fault(tmp_path):
    v = Vehicle(tmp_path, "injection.drive_fault_node=1", "injection.drive_fault_time_s=0.2")
    try:
        assert v.command(mav2.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav2.MAV_RESULT_ACCEPTED
        assert v.command(mav2.MAV_CMD_MISSION_START) == mav2.MAV_RESULT_ACCEPTED
        text = v.recv("STATUSTEXT", 10, lambda m: "-> FAULT" in m.text).text       # sent before the heartbeat
        assert "RUNNING -> FAULT: drive 1 statusword" in text
        hb = v.recv("HEARTBEAT", 5, lambda m: m.system_status == mav2.MAV_STATE_CRITICAL)
        assert hb.custom_mode == 5                                              # FAULT, held
        time.sleep(0.5)
        assert v.fw.poll() is None                                              # no silent exit either
        assert v.command(mav2.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1) == mav2.MAV_RESULT_ACCEPTED
        hb = v.recv("HEARTBEAT", 10, lambda m: m.system_status == mav2.MAV_STATE_STANDBY)
        assert hb.custom_mode == 1                                              # READY again
        assert v.command(mav2.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav2.MAV_RESULT_ACCEPTED
        assert v.command(mav2.MAV_CMD_MISSION_START) == mav2.MAV_RESULT_ACCEPTED
        v.recv("HEARTBEAT", 10, lambda m: m.system_status == mav2.MAV_STATE_ACTIVE)
    finally:
        v.close()


def test_remote_address_needs_the_flag():
    from firmware_sim.mavlink_link import MavlinkLink

    with pytest.raises(ValueError, match="not loopback"):
        MavlinkLink("192.0.2.10", 14550, False, 1, 1, 10, [], lambda: None, lambda c, p: 0, lambda *a: None)


def _raw_sender(target, key=None):
    """A MAVLink 2 sender on its own socket, signing with ``key`` (None: unsigned)."""
    mav = mav2.MAVLink(None, srcSystem=254, srcComponent=1)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    return lambda msg: sock.sendto(msg.pack(mav), target), sock


def test_signing(tmp_path):
    key = bytes(range(32))
    (tmp_path / "key").write_text(key.hex())
    v = Vehicle(tmp_path, f"firmware.mavlink_signing_key='{tmp_path / 'key'}'")
    try:
        v.gcs.setup_signing(key, sign_outgoing=True)
        hb = v.recv("HEARTBEAT", 5)
        assert hb._signed                                                   # the vehicle signs what it sends
        assert v.param_set("CTL_K5", 6.0) == 6.0                             # signed set: obeyed
        target = next(iter(v.gcs.clients))
        unsigned, s1 = _raw_sender(target)
        wrong, s2 = _raw_sender(target, bytes(32))
        unsigned(v.gcs.mav.param_set_encode(1, 1, b"CTL_K5", 9.0, mav2.MAV_PARAM_TYPE_REAL32))
        wrong(v.gcs.mav.param_set_encode(1, 1, b"CTL_K5", 8.0, mav2.MAV_PARAM_TYPE_REAL32))
        wrong(v.gcs.mav.command_long_encode(1, 1, mav2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        unsigned(v.gcs.mav.param_request_read_encode(1, 1, b"CTL_K4", -1))  # unsigned requests are fine
        time.sleep(0.3)
        s1.close()
        s2.close()
        v.gcs.mav.param_request_read_send(1, 1, b"CTL_K5", -1)
        assert v.recv("PARAM_VALUE", 5, lambda m: m.param_id == "CTL_K5").param_value == 6.0   # unchanged
        hb = v.recv("HEARTBEAT", 5)
        assert not hb.base_mode & mav2.MAV_MODE_FLAG_SAFETY_ARMED           # the wrongly signed arm was dropped
    finally:
        summary = v.close()
    assert summary["mavlink"]["signature_rejected"] == 3
    assert summary["mavlink"]["accepted_sets"] == 1


def test_bad_signing_key_file(tmp_path):
    from firmware_sim.mavlink_link import load_signing_key

    (tmp_path / "k").write_bytes(b"short")
    with pytest.raises(ValueError, match="need 32 raw bytes or 64 hex digits, got 5 bytes"):
        load_signing_key(str(tmp_path / "k"))
    with pytest.raises(ValueError, match="No such file"):
        load_signing_key(str(tmp_path / "missing"))

