"""The plant's emulated CiA 402 drives against a canopen test master, over udp_multicast
between processes: boot-up, SDO, the power state machine, SYNC/TPDO/RPDO timing, watchdogs."""

import itertools
import time

import can
import canopen
import pytest
from canopen_master import Master, PlantUnderTest, enable

from bus.cia402 import State, decode_state
from plant_emulator.disturbances import Zero
from plant_emulator.drivetrain import MotorParameters
from plant_emulator.robot import InitialState, RobotParameters
from plant_emulator.world import World


@pytest.fixture()
def plant(tmp_path):
    p = PlantUnderTest(tmp_path, "disturbance.kind='none'")
    yield p
    if p.proc.poll() is None:
        p.stop()


@pytest.fixture()
def master(plant):
    m = Master(plant)
    yield m
    m.close()


def test_boot_up_then_heartbeat(plant):
    seen = {}
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline and len(seen) < 4:
        msg = plant.listener.recv(0.5)
        if msg is not None and msg.arbitration_id in (0x701, 0x702):
            seen.setdefault((msg.arbitration_id, msg.data[0]), time.monotonic())
    assert (0x701, 0x00) in seen and (0x702, 0x00) in seen          # boot-up
    assert (0x701, 0x7F) in seen and (0x702, 0x7F) in seen          # heartbeat: PRE-OPERATIONAL


def test_sdo_reads_writes_and_aborts(master):
    d = master.nodes[1]
    assert d.sdo[0x6076].raw == 1000
    assert d.sdo[0x1000].raw == 0x00020192
    assert d.sdo[0x6041].raw == 0x0240                # SWITCH ON DISABLED + remote
    d.sdo[0x6060].raw = 10
    assert d.sdo[0x6061].raw == 10                    # modes of operation display follows
    with pytest.raises(canopen.SdoAbortedError) as e:
        d.sdo[0x6060].raw = 3                         # profile velocity: not supported (0x6502)
    assert e.value.code == 0x06090030
    with pytest.raises(canopen.SdoAbortedError) as e:
        d.sdo.upload(0x6099, 0)
    assert e.value.code == 0x06020000
    with pytest.raises(canopen.SdoAbortedError) as e:
        d.sdo.download(0x6041, 0, b"\x00\x00")
    assert e.value.code == 0x06010002


def test_enable_sequence_and_fault_reset(master):
    master.nmt_start()
    time.sleep(0.05)
    master.nodes[1].sdo[0x6060].raw = 10
    master.nodes[2].sdo[0x6060].raw = 10
    master.sync()
    assert decode_state(master.statusword(1)) == State.SWITCH_ON_DISABLED
    steps = [(0x06, 0x0221, State.READY_TO_SWITCH_ON), (0x07, 0x0233, State.SWITCHED_ON),
             (0x0F, 0x0237, State.OPERATION_ENABLED)]
    for cw, sw, state in steps:
        master.cycle(cw)
        assert master.statusword(1) == sw and decode_state(master.statusword(2)) == state
    master.cycle(0x0B)  # quick stop (bit 2 = 0) → QUICK STOP ACTIVE → done: SWITCH ON DISABLED (0x605A = 2)
    assert decode_state(master.statusword(1)) == State.SWITCH_ON_DISABLED
    for cw in (0x06, 0x07, 0x0F):
        master.cycle(cw)
    # RPDO watchdog: SYNCs continue without RPDO; 0x2002 = 3 periods → fault on the 4th
    for _ in range(4):
        master.sync()
    assert decode_state(master.statusword(1)) == State.FAULT
    assert master.statusword(1) == 0x0208
    time.sleep(0.05)
    assert (1, 0x8250) in master.emcy and (2, 0x8250) in master.emcy
    assert master.nodes[1].sdo[0x6077].raw == 0        # torque actual: zero in FAULT
    master.cycle(0x80)                                 # fault reset: rising edge of bit 7
    assert decode_state(master.statusword(1)) == State.SWITCH_ON_DISABLED
    assert master.nodes[1].sdo[0x1001].raw == 0        # error register cleared
    assert master.nodes[1].sdo[0x2010][3].raw == 1     # one watchdog trip counted


def test_sync_latches_position_and_rpdo_applies_at_next_sync(master):
    enable(master)                       # SYNCs 1–3 (torque 0); OPERATION ENABLED from SYNC 3
    for _ in range(40):
        master.cycle(0x0F, (200, -50))   # RPDO before SYNC k is applied at SYNC k
    # the same world in process: at SYNC k latch, then apply the torque of RPDO k, then one period
    world = World(RobotParameters(), InitialState(), Zero(), MotorParameters(), 4096, 2.5e-4)
    expected_r, expected_l = [], []
    for torque in [(0.0, 0.0)] * 3 + [(0.2, -0.05)] * 40:
        right, left = world.counts()
        expected_r.append(right)
        expected_l.append(left)
        world.command(*torque)
        world.advance(0.002)
    assert [p for _, _, p, _ in master.tpdos[1]] == expected_r
    assert [p for _, _, p, _ in master.tpdos[2]] == expected_l
    assert expected_r[:4] == [0, 0, 0, 0] and expected_r[-1] > 20 and expected_l[-1] < expected_r[-1]
    assert decode_state(master.statusword(1)) == State.OPERATION_ENABLED


def test_sample_time_stamp_is_physics_time_in_lockstep(master):
    enable(master)
    stamps = []
    for _ in range(5):
        master.cycle(0x0F)
        stamps.append(master.last()[1][3])
    # 0x1006 = 2000 µs: one control period of physics per SYNC
    assert [b - a for a, b in itertools.pairwise(stamps)] == [2000] * 4


def test_saturation_sets_internal_limit_and_emcy(master):
    enable(master)
    master.cycle(0x0F, (3500, 0))    # beyond 0x6072 = 3000 ‰
    master.cycle(0x0F, (3500, 0))
    assert master.statusword(1) & (1 << 11)
    assert not master.statusword(2) & (1 << 11)
    time.sleep(0.05)
    assert (1, 0x8311) in master.emcy
    assert master.nodes[1].sdo[0x6077].raw == 3000
    assert master.nodes[1].sdo[0x2010][4].raw >= 1


def test_sync_watchdog(master):
    master.nodes[1].sdo[0x2003].raw = 50_000   # 50 ms window; drive 2 keeps the default 20 ms
    enable(master, sync_window_us=None)
    time.sleep(0.2)
    master.sync()
    # drive 1 with its 50 ms window, drive 2 with the default 20 ms: both tripped
    assert decode_state(master.statusword(1)) == State.FAULT
    assert decode_state(master.statusword(2)) == State.FAULT
    time.sleep(0.05)
    assert (1, 0x8700) in master.emcy and (2, 0x8700) in master.emcy


def test_master_heartbeat_watchdog(master):
    """In lockstep the consumer (0x1016) faults when the master's heartbeat is late on the clock and
    in plant time (100 ms = 50 SYNCs of 0x1006 = 2 ms): wall time alone, as a stalled plant sees it,
    is not enough."""
    for node in master.nodes.values():
        node.sdo[0x1016][1].raw = (0x7F << 16) | 100   # consume node 0x7F, 100 ms
    enable(master)
    for _ in range(3):
        master.bus.send(can.Message(arbitration_id=0x77F, data=b"\x05", is_extended_id=False))
        master.cycle(0x0F)
    time.sleep(0.3)                              # wall time alone, no SYNC: plant time stands still
    for _ in range(40):                          # 80 ms of plant time: within the 100 ms
        master.cycle(0x0F)
    assert decode_state(master.statusword(1)) == State.OPERATION_ENABLED
    for _ in range(30):                          # SYNC and RPDO go on past 100 ms, the heartbeat does not
        master.cycle(0x0F)
    assert decode_state(master.statusword(1)) == State.FAULT
    assert (1, 0x8130) in master.emcy and (2, 0x8130) in master.emcy


def test_torque_when_not_enabled_is_rejected_and_counted(master):
    master.nmt_start()
    time.sleep(0.05)
    for _ in range(5):
        master.cycle(0x00, (500, 500))    # disable voltage + torque: not applied
    assert master.nodes[1].sdo[0x6077].raw == 0
    assert master.nodes[1].sdo[0x2010][2].raw == 5
