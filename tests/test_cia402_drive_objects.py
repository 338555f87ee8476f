"""The emulated drive in process, around its state machine: the objects it serves over SDO
(live values, range checks), NMT (CiA 301 states, reset), the heartbeat on a lockstep clock, the
fault reaction's EMCY and error register, torque saturation, and the TPDO it latches.

Expected values come from the standards (CiA 301 NMT states and heartbeat, EMCY layout, error
register bits; CiA 402 objects) and from the EDS defaults the drive is documented to start with.
"""

from __future__ import annotations

import struct

import pytest
from canopen.sdo import SdoAbortedError
from test_cia402_drive import OE, SOD, Bench

from bus.canopen_link import network_on
from bus.cia301 import NMT_PRE_OPERATIONAL, NMT_RESET_COMMUNICATION, NMT_RESET_NODE, NMT_START, NMT_STOP
from plant_emulator.drive import EmulatedDrive

# CiA 301 heartbeat states
BOOTUP, STOPPED, OPERATIONAL, PRE_OPERATIONAL = 0x00, 0x04, 0x05, 0x7F


def _obj(bench: Bench, index: int, sub: int):
    entry = bench.drive.node.object_dictionary[index]
    return entry[sub] if hasattr(entry, "subindices") else entry


def read(bench: Bench, index: int, sub: int = 0) -> int:
    """An SDO upload as the drive's server answers it (its read callback, decoded by the OD)."""
    return _obj(bench, index, sub).decode_raw(bench.drive.node.get_data(index, sub))


def write(bench: Bench, index: int, sub: int, value: int) -> None:
    """An SDO download as the drive's server takes it (encoded with the object's EDS type)."""
    bench.drive.node.set_data(index, sub, _obj(bench, index, sub).encode_raw(value))


def emcy(frames, node=1):
    """(code, error register, vendor bytes) of every EMCY of ``node`` (CiA 301: u16, u8, 5 bytes)."""
    return [(int.from_bytes(d[:2], "little"), d[2], d[3:]) for i, d in frames if i == 0x80 + node]


def test_live_objects_read_over_sdo():
    bench = Bench()
    bench.reach(OE)
    bench.cycle(0x0F, 250)
    d = bench.drive
    assert read(bench, 0x6041) == d.statusword() == 0x0237        # OE + voltage + remote
    assert read(bench, 0x6040) == 0x0F
    assert read(bench, 0x6060) == read(bench, 0x6061) == 10
    assert read(bench, 0x6077) == 250                              # torque actual ‰
    d.tpdo(1000, 0)
    d.tpdo(1040, 0)                                                # +40 increments in one 0x1006 period
    assert read(bench, 0x6064) == 1040
    assert read(bench, 0x606C) == round(40 * 1e6 / d.cycle_period_us)
    assert read(bench, 0x1001) == 0


def test_diagnostics_object_counts():
    bench = Bench()
    bench.reach(OE)
    bench.drive.diagnostics.update(malformed=3, rejected=4, watchdog_trips=5, saturated=6)
    assert [read(bench, 0x2010, s) for s in (1, 2, 3, 4)] == [3, 4, 5, 6]


@pytest.mark.parametrize(("index", "sub", "bad"), [
    (0x6060, 0, 3),            # profile velocity: not a supported mode (0x6502)
    (0x6076, 0, 0),            # rated torque 0
    (0x1006, 0, 0),            # cycle period 0
    (0x608F, 1, 0),            # encoder increments 0
    (0x6091, 1, 0),            # gear motor revolutions 0
    (0x6091, 2, 0),            # gear shaft revolutions 0
])
def test_out_of_range_writes_abort_and_change_nothing(index, sub, bad):
    bench = Bench()
    d = bench.drive
    before = (d.mode, d.rated_torque_mnm, d.cycle_period_us, d.increments, d.gear)
    with pytest.raises(SdoAbortedError) as e:
        write(bench, index, sub, bad)
    assert e.value.code == 0x06090030                              # value range exceeded
    assert (d.mode, d.rated_torque_mnm, d.cycle_period_us, d.increments, d.gear) == before


def test_configuration_writes_take_effect():
    bench = Bench()
    d = bench.drive
    for index, sub, value in [(0x6076, 0, 2500), (0x6072, 0, 1200), (0x2002, 0, 7), (0x2003, 0, 30_000),
                              (0x1017, 0, 50), (0x1006, 0, 1000), (0x608F, 1, 2048), (0x6091, 1, 9),
                              (0x6091, 2, 2), (0x1016, 1, (0x7F << 16) | 120)]:
        write(bench, index, sub, value)
    assert (d.rated_torque_mnm, d.max_torque_permille, d.rpdo_watchdog_cycles, d.sync_window_ns) == \
        (2500, 1200, 7, 30_000_000)
    assert (d.heartbeat_ms, d.cycle_period_us, d.increments, d.gear) == (50, 1000, 2048, (9, 2))
    assert (d.consumer_node, d.consumer_ms) == (0x7F, 120)
    bench.reach(OE)
    bench.cycle(0x0F, 500)
    assert d.torque_nm() == pytest.approx(500e-3 * 2500e-3)        # ‰ of 0x6076 [mN·m] → N·m


def test_nmt_states_and_commands():
    bench = Bench()
    d = bench.drive
    assert d.nmt_state == OPERATIONAL
    d.on_nmt(NMT_PRE_OPERATIONAL, 0)
    assert d.nmt_state == PRE_OPERATIONAL
    assert d.tpdo(5, 0) is None                                    # no PDO outside OPERATIONAL
    d.on_rpdo(0x06, 100)
    assert d.pending is None and d.diagnostics["rejected"] == 1
    d.on_nmt(NMT_START, 0)
    bench.reach(OE)
    d.on_nmt(NMT_STOP, 0)
    assert d.nmt_state == STOPPED and bench.state() == SOD         # no operation while stopped
    d.on_nmt(0x42, 0)                                              # not an NMT command
    assert d.nmt_state == STOPPED and d.diagnostics["malformed"] == 1


@pytest.mark.parametrize("command", [NMT_RESET_NODE, NMT_RESET_COMMUNICATION])
def test_nmt_reset_restores_the_defaults_and_boots(command):
    bench = Bench(quick_stop_option=6)
    write(bench, 0x6076, 0, 2500)
    bench.reach(OE)
    bench.frames.clear()
    bench.drive.on_nmt(command, 0)
    d = bench.drive
    assert bench.frames == [(0x701, bytes([BOOTUP]))]
    assert (d.nmt_state, bench.state(), d.rated_torque_mnm, d.quick_stop_option, d.mode) == \
        (PRE_OPERATIONAL, SOD, 1000, 2, 0)
    assert read(bench, 0x6040) == 0 and d.target_permille == 0


def test_no_heartbeat_before_the_boot_up_message():
    frames = []
    drive = EmulatedDrive(1, Bench.codec, network_on(None), lambda i, d: frames.append((i, d)), lambda k, t: None)
    assert not drive.heartbeat_due(10**9) and frames == []      # not booted yet


def test_heartbeat_on_a_lockstep_clock():
    """0x1017 = 100 ms: over 1 s of the drive's time, serviced every ms, 10 heartbeats carrying the
    NMT state; none with 0x1017 = 0."""
    bench = Bench()
    bench.drive.heartbeat_ms = 100
    bench.frames.clear()
    sent = sum(bench.drive.heartbeat_due(t * 1_000_000) for t in range(1000))
    assert sent == 10 and bench.frames == [(0x701, bytes([OPERATIONAL]))] * 10
    bench.drive.heartbeat_ms = 0
    assert not any(bench.drive.heartbeat_due(t * 1_000_000) for t in range(1000, 2000))


def test_fault_reaction_emcy_and_error_register():
    """EMCY (CiA 301): the code, the error register (generic bit 0; communication bit 4 for the
    0x8xxx codes) and the node id in the first vendor byte; the error register readable at 0x1001."""
    bench = Bench()
    bench.reach(OE)
    bench.cycle(0x0F, 400)
    bench.frames.clear()
    bench.drive.fault(0x8250, "test: RPDO timeout", watchdog=True)
    assert emcy(bench.frames) == [(0x8250, 0b1_0001, bytes([1, 0, 0, 0, 0]))]
    assert read(bench, 0x1001) == 0b1_0001 and bench.drive.applied_permille == 0
    assert bench.drive.diagnostics["watchdog_trips"] == 1
    bench.drive.fault(0x5000, "test: again", watchdog=True)         # already in FAULT: counted, no EMCY
    assert bench.drive.diagnostics["watchdog_trips"] == 2 and len(emcy(bench.frames)) == 1
    other = Bench()
    other.drive.fault(0x5000, "test: device")
    assert emcy(other.frames)[-1][:2] == (0x5000, 0b1)              # not a communication error
    assert other.drive.diagnostics["watchdog_trips"] == 0


def test_saturation_limits_sets_bit_11_and_one_emcy_per_episode():
    bench = Bench()
    bench.reach(OE)
    bench.frames.clear()
    bench.events.clear()
    for torque in (3500, -3600, 3001):
        sw = bench.cycle(0x0F, torque)
        assert bench.drive.applied_permille == (3000 if torque > 0 else -3000) and sw == 0x0A37  # OE + bit 11
    assert bench.events == [("saturation", "drive 1: target 3500 ‰ beyond max torque 3000 ‰")]
    assert [c for c, _, _ in emcy(bench.frames)] == [0x8311]        # one EMCY for the episode
    assert bench.drive.diagnostics["saturated"] == 3
    sw = bench.cycle(0x0F, 3000)                                    # at the limit: not beyond it
    assert bench.drive.applied_permille == 3000 and not sw & (1 << 11)
    bench.cycle(0x0F, 3100)
    assert [c for c, _, _ in emcy(bench.frames)] == [0x8311, 0x8311]  # a new episode


def test_torque_outside_operation_enabled_or_cst_is_rejected():
    bench = Bench()
    bench.cycle(0x00, 500)
    bench.cycle(0x00, 0)                                            # zero torque is no rejection
    assert bench.drive.applied_permille == 0 and bench.drive.diagnostics["rejected"] == 1
    bench.reach(OE)
    bench.drive.node.set_data(0x6060, 0, (4).to_bytes(1, "little", signed=True))  # profile torque
    bench.cycle(0x0F, 500)
    assert bench.drive.applied_permille == 0 and bench.drive.diagnostics["rejected"] == 2


def test_tpdo_carries_statusword_position_and_stamp():
    bench = Bench()
    bench.reach(OE)
    data = bench.drive.tpdo(-123456, 4242)
    assert data == struct.pack("<HiH", 0x0237, -123456, 4242)      # EDS mapping 0x6041, 0x6064, 0x2001


def test_a_subindex_of_another_object_is_not_a_diagnostics_counter():
    bench = Bench()
    bench.drive.diagnostics["malformed"] = 9
    assert read(bench, 0x608F, 1) == 4096 and read(bench, 0x6091, 1) == bench.drive.gear[0]  # EDS values


def test_heartbeat_of_1_ms_is_sent_every_ms():
    """The shortest producer time: one heartbeat at each 1 ms of the drive's clock, on the dot."""
    bench = Bench()
    bench.drive.heartbeat_ms = 1
    assert sum(bench.drive.heartbeat_due(t * 1_000_000) for t in range(20)) == 20


@pytest.mark.parametrize("code", [0x8130, 0x8250, 0x8311, 0x8700, 0x8FFF])
def test_communication_codes_set_the_communication_bit(code):
    bench = Bench()
    bench.drive.fault(code, "test")
    assert emcy(bench.frames)[-1][:2] == (code, 0b1_0001)


@pytest.mark.parametrize("code", [0x1000, 0x5000, 0x7FFF, 0x9001])
def test_other_codes_set_only_the_generic_bit(code):
    bench = Bench()
    bench.drive.fault(code, "test")
    assert emcy(bench.frames)[-1][:2] == (code, 0b1)


def test_fault_event_names_cause_code_and_state():
    bench = Bench()
    bench.reach(OE)
    bench.events.clear()
    bench.drive.fault(0x8250, "no RPDO")
    assert bench.events == [("fault", "drive 1: no RPDO (EMCY 0x8250) in OPERATION ENABLED")]


def test_every_rejected_rpdo_is_counted():
    bench = Bench()
    bench.drive.on_nmt(NMT_PRE_OPERATIONAL, 0)
    for _ in range(3):
        bench.drive.on_rpdo(0x0F, 0)
    assert bench.drive.diagnostics["rejected"] == 3


def test_velocity_actual_is_increments_per_second():
    bench = Bench()                                  # 0x1006 = 2000 µs
    bench.drive.tpdo(0, 0)
    bench.drive.tpdo(100_000, 0)
    assert bench.drive.velocity == 50_000_000        # 100 000 increments in 2 ms


def test_a_sync_without_rpdo_keeps_the_last_command():
    """Synchronous RPDO: a SYNC with no new RPDO applies nothing new and keeps the state."""
    bench = Bench()
    bench.reach(OE)
    bench.cycle(0x0F, 200)
    for _ in range(3):                                # 0x2002 = 3 periods tolerated
        bench.now_ns += 2_000_000
        bench.drive.on_sync(bench.now_ns)
        assert bench.state() == OE and bench.drive.applied_permille == 200


def test_rpdo_watchdog_counts_sync_periods_after_the_first_rpdo():
    """0x2002 = 3: FAULT (EMCY 0x8250) at the 4th SYNC in a row without RPDO, in OPERATION
    ENABLED; not before any RPDO was seen (a master that has not started yet)."""
    bench = Bench()
    for _ in range(10):                               # no RPDO ever: no watchdog
        bench.now_ns += 2_000_000
        bench.drive.on_sync(bench.now_ns)
    assert bench.state() == SOD
    bench.reach(OE)
    bench.frames.clear()
    for k in range(4):
        bench.now_ns += 2_000_000
        bench.drive.on_sync(bench.now_ns)
        assert bench.state() == (OE if k < 3 else "FAULT")
    assert [c for c, _, _ in emcy(bench.frames)] == [0x8250]
    assert bench.events[-1] == ("fault", "drive 1: no RPDO for 4 SYNC periods (EMCY 0x8250) in OPERATION ENABLED")
    assert bench.drive.diagnostics["watchdog_trips"] == 1 and bench.drive.last_sync_ns == bench.now_ns


def test_internal_limit_clears_when_the_drive_leaves_operation_enabled():
    bench = Bench()
    bench.reach(OE)
    assert bench.cycle(0x0F, 3500) & (1 << 11)
    assert not bench.cycle(0x07, 3500) & (1 << 11)   # disable operation: no torque, no limit


def test_nmt_events_are_logged():
    bench = Bench()
    bench.reach(OE)
    bench.events.clear()
    bench.drive.on_nmt(NMT_STOP, 0)
    bench.drive.on_nmt(0x42, 0)
    bench.drive.on_nmt(0x42, 0)
    bench.drive.on_nmt(NMT_RESET_NODE, 0)
    assert bench.events == [("cia402", "drive 1 NMT stopped: operation disabled"), ("nmt", "drive 1 NMT state 4"),
                            ("bad_input", "drive 1: unknown NMT command 0x42"),
                            ("bad_input", "drive 1: unknown NMT command 0x42"), ("nmt", "drive 1 boot-up")]
    assert bench.drive.diagnostics["malformed"] == 2


def test_smallest_positive_values_are_accepted():
    bench = Bench()
    for index, sub in [(0x6076, 0), (0x1006, 0), (0x608F, 1), (0x6091, 1), (0x6091, 2)]:
        write(bench, index, sub, 1)
    d = bench.drive
    assert (d.rated_torque_mnm, d.cycle_period_us, d.increments, d.gear) == (1, 1, 1, (1, 1))


def test_consumer_heartbeat_entry_is_node_and_time():
    bench = Bench()
    write(bench, 0x1016, 1, (0x05 << 16) | 250)
    assert (bench.drive.consumer_node, bench.drive.consumer_ms) == (5, 250)


def test_controlword_written_over_sdo_acts_at_once():
    bench = Bench()
    write(bench, 0x6040, 0, 0x06)
    assert bench.state() == "READY TO SWITCH ON"


def test_other_subindices_leave_the_gear_alone():
    bench = Bench()
    gear = bench.drive.gear
    write(bench, 0x608F, 2, 3)                     # encoder motor revolutions: not the gear
    assert bench.drive.gear == gear


def test_a_new_heartbeat_time_applies_from_now():
    bench = Bench()
    bench.drive.heartbeat_due(0)
    write(bench, 0x1017, 0, 10)                      # 10 ms, written at 5 ms: the next one at once
    assert bench.drive.heartbeat_due(5_000_000) and not bench.drive.heartbeat_due(14_000_000)
    assert bench.drive.heartbeat_due(15_000_000)
