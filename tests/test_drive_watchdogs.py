"""The emulated drive's time-based watchdogs in process, on the drive's own clock (the ``now_ns``
the plant hands it), never wall time: the SYNC window (0x2003, µs), the master heartbeat consumer
(0x1016 sub 1: node in bits 16..22, time in ms in bits 0..15; 0 ms disables it) and the RPDO
watchdog (0x2002, SYNC periods).

Expected behaviour from CiA 301 (heartbeat consumer: an error once the time since the last
heartbeat of the watched node exceeds the consumer time; EMCY 0x8130 "life guard / heartbeat
error"; error register bit 0 generic, bit 4 communication) and from the drive's documented
objects (EDS defaults: 20 000 µs SYNC window, 3 RPDO periods, consumer of node 0x7F disabled).
A watchdog acts only in NMT OPERATIONAL and OPERATION ENABLED.
"""

from __future__ import annotations

from test_cia402_drive import OE, SO, Bench
from test_cia402_drive_objects import emcy, write

from bus.cia301 import NMT_PRE_OPERATIONAL

MS = 1_000_000
FAULT = "FAULT"
GENERIC_AND_COMMUNICATION = 0b1_0001


def _enabled(**objects) -> Bench:
    """A drive in OPERATION ENABLED, its last SYNC at ``bench.now_ns``, ``objects`` written first."""
    bench = Bench()
    for (index, sub), value in objects.get("sdo", {}).items():
        write(bench, index, sub, value)
    bench.reach(OE)
    bench.frames.clear()
    bench.events.clear()
    return bench


def test_sync_window_trips_only_once_exceeded():
    bench = _enabled()
    last = bench.now_ns
    assert bench.drive.last_sync_ns == last
    bench.drive.check_watchdogs(last + 20 * MS)   # exactly the 20 ms default window: still fine
    assert bench.state() == OE and bench.frames == []
    bench.drive.check_watchdogs(last + 20 * MS + 1)
    assert bench.state() == FAULT
    assert emcy(bench.frames) == [(0x8700, GENERIC_AND_COMMUNICATION, b"\x01\x00\x00\x00\x00")]
    assert bench.events == [("fault", "drive 1: no SYNC for 20.0 ms (EMCY 0x8700) in OPERATION ENABLED")]
    assert bench.drive.diagnostics["watchdog_trips"] == 1
    assert bench.drive.applied_permille == 0


def test_sync_window_is_the_written_one_and_zero_disables_it():
    bench = _enabled(sdo={(0x2003, 0): 50_000})
    bench.drive.check_watchdogs(bench.now_ns + 49 * MS)
    assert bench.state() == OE
    bench.drive.check_watchdogs(bench.now_ns + 51 * MS)
    assert bench.state() == FAULT
    assert bench.events[-1][1].startswith("drive 1: no SYNC for 51.0 ms")
    off = _enabled(sdo={(0x2003, 0): 0})
    off.drive.check_watchdogs(off.now_ns + 10_000 * MS)
    assert off.state() == OE and off.drive.diagnostics["watchdog_trips"] == 0


def test_sync_window_waits_for_the_first_sync():
    bench = Bench()
    for cw in (0x06, 0x07, 0x0F):                 # enabled over SDO: no SYNC seen yet
        write(bench, 0x6040, 0, cw)
    assert bench.state() == OE and bench.drive.last_sync_ns is None
    bench.drive.check_watchdogs(10_000 * MS)
    assert bench.state() == OE


def test_watchdogs_act_only_when_operational_and_enabled():
    bench = Bench()
    bench.reach(SO)                               # switched on, not enabled: no torque to stop
    bench.drive.check_watchdogs(bench.now_ns + 1_000 * MS)
    assert bench.state() == SO
    bench = _enabled(sdo={(0x1016, 1): (0x7F << 16) | 100})
    bench.drive.on_master_heartbeat(0x7F, bench.now_ns)
    bench.drive.on_nmt(NMT_PRE_OPERATIONAL, bench.now_ns)   # CiA 301: no PDOs, no SYNC expected
    bench.drive.check_watchdogs(bench.now_ns + 1_000 * MS)
    assert bench.state() == OE and bench.drive.diagnostics["watchdog_trips"] == 0


def test_master_heartbeat_lost_after_the_consumer_time():
    bench = _enabled(sdo={(0x1016, 1): (0x7F << 16) | 100, (0x2003, 0): 0})
    t0 = bench.now_ns
    bench.drive.on_master_heartbeat(0x05, t0 - 50 * MS)   # another node's heartbeat: not watched
    assert bench.drive.last_master_hb_ns is None
    bench.drive.check_watchdogs(t0 + 1_000 * MS)  # none seen yet: nothing to lose
    assert bench.state() == OE
    bench.drive.on_master_heartbeat(0x7F, t0)
    assert bench.drive.last_master_hb_ns == t0
    bench.drive.check_watchdogs(t0 + 100 * MS)
    assert bench.state() == OE
    bench.drive.on_master_heartbeat(0x05, t0 + 100 * MS)  # still not the master
    bench.drive.check_watchdogs(t0 + 100 * MS + 1)
    assert bench.state() == FAULT
    assert emcy(bench.frames) == [(0x8130, GENERIC_AND_COMMUNICATION, b"\x01\x00\x00\x00\x00")]
    assert bench.events == [("fault", "drive 1: master heartbeat lost for 100.0 ms (EMCY 0x8130) "
                                      "in OPERATION ENABLED")]
    assert bench.drive.diagnostics["watchdog_trips"] == 1


def test_each_master_heartbeat_restarts_the_consumer_time():
    bench = _enabled(sdo={(0x1016, 1): (0x7F << 16) | 100, (0x2003, 0): 0})
    t = bench.now_ns
    for _ in range(20):                            # a heartbeat every 90 ms for 1.8 s
        bench.drive.on_master_heartbeat(0x7F, t)
        t += 90 * MS
        bench.drive.check_watchdogs(t)
    assert bench.state() == OE


def test_a_disabled_consumer_ignores_the_master():
    bench = _enabled(sdo={(0x2003, 0): 0})        # default 0x1016: node 0x7F, 0 ms
    bench.drive.on_master_heartbeat(0x7F, bench.now_ns)
    assert bench.drive.last_master_hb_ns is None
    bench.drive.check_watchdogs(bench.now_ns + 10_000 * MS)
    assert bench.state() == OE


def test_both_overdue_is_one_trip_with_the_sync_cause():
    bench = _enabled(sdo={(0x1016, 1): (0x7F << 16) | 100})
    bench.drive.on_master_heartbeat(0x7F, bench.now_ns)
    bench.drive.check_watchdogs(bench.now_ns + 500 * MS)
    assert [c for c, _, _ in emcy(bench.frames)] == [0x8700]
    assert bench.drive.diagnostics["watchdog_trips"] == 1
    bench.drive.check_watchdogs(bench.now_ns + 600 * MS)   # in FAULT: no watchdog runs
    assert bench.drive.diagnostics["watchdog_trips"] == 1 and len(emcy(bench.frames)) == 1


def test_rpdo_watchdog_zero_disables_it_and_it_needs_operation_enabled():
    bench = _enabled(sdo={(0x2002, 0): 0})
    for _ in range(50):
        bench.now_ns += 2 * MS
        bench.drive.on_sync(bench.now_ns)
    assert bench.state() == OE
    bench = Bench()
    bench.reach(SO)
    for _ in range(50):
        bench.now_ns += 2 * MS
        bench.drive.on_sync(bench.now_ns)
    assert bench.state() == SO and bench.drive.diagnostics["watchdog_trips"] == 0
    assert bench.drive.cycles_without_rpdo == 50


def test_lockstep_master_heartbeat_is_lost_only_when_late_on_the_clock_and_in_plant_time():
    bench = _enabled(sdo={(0x1016, 1): (0x7F << 16) | 100, (0x2003, 0): 0})
    t0, p0 = bench.now_ns, 5_000 * MS
    bench.drive.on_master_heartbeat(0x7F, t0, p0)
    bench.drive.check_watchdogs(t0 + 900 * MS, p0 + 20 * MS)   # a stalled plant: the clock alone runs on
    assert bench.state() == OE
    bench.drive.check_watchdogs(t0 + 30 * MS, p0 + 900 * MS)   # a bench faster than real time: plant time alone
    assert bench.state() == OE
    bench.drive.check_watchdogs(t0 + 100 * MS + 1, p0 + 100 * MS + 1)   # the master stopped: both
    assert bench.state() == FAULT
