"""The emulated drive after power-up and after an NMT reset (CiA 301 "reset node" / "reset
communication": the application restarts from its defaults): no torque, no limit flag, no stale
position or velocity, the RPDO watchdog disarmed until the master's first RPDO, and the heartbeat
consumer back at the EDS default (node 0x7F, 0 ms = off). Driven in process, on the drive's clock.
"""

from __future__ import annotations

import pytest
from test_cia402_drive import OE, SOD, Bench
from test_cia402_drive_objects import read, write

from bus.cia301 import NMT_RESET_COMMUNICATION, NMT_RESET_NODE, NMT_START

MS = 1_000_000


def _dirty(bench: Bench) -> None:
    """Run the drive hard: saturated torque, a moved encoder, a master heartbeat consumer."""
    write(bench, 0x1016, 1, (0x05 << 16) | 250)
    bench.reach(OE)
    bench.cycle(0x0F, 5000)                        # beyond 0x6072 = 3000 ‰: saturated
    bench.drive.tpdo(1234, 0)
    bench.drive.tpdo(1300, 0)
    assert bench.drive.saturated and bench.drive.applied_permille == 3000 and bench.drive.velocity != 0


def _fresh_state(bench: Bench) -> None:
    d = bench.drive
    assert bench.state() == SOD
    assert d.statusword() & (1 << 11) == 0         # internal limit not active
    assert read(bench, 0x6077) == 0 and d.torque_nm() == 0.0
    assert read(bench, 0x606C) == 0 and read(bench, 0x6064) == 0
    assert (d.consumer_node, d.consumer_ms) == (0x7F, 0)
    assert not d.rpdo_seen


@pytest.mark.parametrize("command", [NMT_RESET_NODE, NMT_RESET_COMMUNICATION])
def test_reset_restarts_the_application_from_its_defaults(command):
    bench = Bench()
    _dirty(bench)
    bench.drive.on_nmt(command, bench.now_ns)
    _fresh_state(bench)


def test_power_up_state():
    _fresh_state(Bench())


def test_first_tpdo_velocity_counts_from_zero():
    bench = Bench()
    bench.drive.tpdo(40, 0)                        # 40 increments in one 0x1006 period from 0
    assert read(bench, 0x606C) == round(40 * 1e6 / bench.drive.cycle_period_us)


def test_rpdo_watchdog_needs_a_first_rpdo_even_when_enabled_over_sdo():
    bench = Bench()
    for cw in (0x06, 0x07, 0x0F):                  # enabled by SDO writes, no RPDO ever
        write(bench, 0x6040, 0, cw)
    for _ in range(20):
        bench.now_ns += 2 * MS
        bench.drive.on_sync(bench.now_ns)
    assert bench.state() == OE and bench.drive.diagnostics["watchdog_trips"] == 0


def test_after_a_reset_the_rpdo_watchdog_is_disarmed_again():
    bench = Bench()
    bench.reach(OE)
    bench.drive.on_nmt(NMT_RESET_NODE, bench.now_ns)
    bench.drive.on_nmt(NMT_START, bench.now_ns)
    bench.drive.node.set_data(0x6060, 0, (10).to_bytes(1, "little", signed=True))
    for cw in (0x06, 0x07, 0x0F):
        write(bench, 0x6040, 0, cw)
    for _ in range(20):
        bench.now_ns += 2 * MS
        bench.drive.on_sync(bench.now_ns)
    assert bench.state() == OE


def test_long_gaps_are_reported_in_milliseconds():
    bench = Bench()
    bench.reach(OE)
    bench.drive.check_watchdogs(bench.now_ns + 100_000 * MS)   # 100 s on the drive's clock
    assert bench.events[-1] == ("fault", "drive 1: no SYNC for 100000.0 ms (EMCY 0x8700) in OPERATION ENABLED")
    bench = Bench()
    write(bench, 0x1016, 1, (0x7F << 16) | 100)
    write(bench, 0x2003, 0, 0)
    bench.reach(OE)
    bench.drive.on_master_heartbeat(0x7F, bench.now_ns)
    bench.drive.check_watchdogs(bench.now_ns + 100_000 * MS)
    assert bench.events[-1][1].startswith("drive 1: master heartbeat lost for 100000.0 ms")
