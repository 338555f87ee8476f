"""The firmware's parts without a bus: sample intake with the late-TPDO gate, the supervisor's
time-based loss window and gap log, the enable walk."""

import pytest

from bus import cia402
from firmware_sim.intake import DUPLICATE, FRESH, LATE, LATE_RELEARN_CYCLES, STALE, SampleIntake
from firmware_sim.safety import Mode, SafetyMachine
from firmware_sim.supervisor import LATE as GAP_LATE
from firmware_sim.supervisor import MISSING, Supervisor
from firmware_sim.supervisor import STALE as GAP_STALE

PERIOD_US = 1000
NODES = (1, 2)
SW_ENABLED = 0x0237  # operation enabled, voltage enabled


def _intake(realtime=True):
    return SampleIntake(NODES, PERIOD_US, realtime)


def _cycle(intake, k, latency_us=(300, 320), skip=()):
    """Cycle k: SYNC at k ms; each drive answers ``latency`` µs after it (stamp on the master's clock)."""
    sync = 10_000 + k * PERIOD_US
    intake.begin(sync)
    verdicts = {}
    for n, lat in zip(NODES, latency_us):
        if n not in skip:
            verdicts[n] = intake.offer(n, SW_ENABLED, k * 10, (sync + lat) & 0xFFFF, 0, running=True)
    return verdicts


def test_fresh_duplicate_and_stale():
    intake = _intake()
    assert _cycle(intake, 0) == {1: FRESH, 2: FRESH}
    intake.mark_used(intake.fresh)
    # the same stamp again in the next cycle: the drive latched nothing new
    intake.begin(11_000)
    assert intake.offer(1, SW_ENABLED, 0, (10_000 + 300) & 0xFFFF, 0, running=True) == STALE
    assert intake.offer(2, SW_ENABLED, 10, (11_000 + 320) & 0xFFFF, 0, running=True) == FRESH
    assert intake.offer(2, SW_ENABLED, 10, (11_000 + 320) & 0xFFFF, 0, running=True) == DUPLICATE
    assert intake.stale_seen == {1} and intake.counters["stale_tpdo"] == 1


def test_an_answer_to_the_previous_sync_is_late_never_a_sample():
    intake = _intake()
    for k in range(10):
        assert _cycle(intake, k) == {1: FRESH, 2: FRESH}
        intake.end()
    # cycle 10: drive 1's answer latched at the previous SYNC (one period earlier) arrives now
    intake.begin(10_000 + 10 * PERIOD_US)
    assert intake.offer(1, SW_ENABLED, 0, (10_000 + 9 * PERIOD_US + 300) & 0xFFFF, 0, running=True) == LATE
    assert 1 not in intake.fresh and intake.late_seen == {1}
    # a latch a quarter period later than usual is still this cycle's sample
    assert intake.offer(2, SW_ENABLED, 0, (10_000 + 10 * PERIOD_US + 320 + 240) & 0xFFFF, 0, running=True) == FRESH


def test_a_drive_judged_late_in_a_row_is_relearnt():
    intake = _intake()
    for k in range(10):
        _cycle(intake, k)
        intake.end()
    # the drive's latency drops by 600 µs for good (a load burst ended): judged late, then relearnt
    verdicts = []
    for k in range(10, 10 + LATE_RELEARN_CYCLES + 2):
        verdicts.append(_cycle(intake, k, latency_us=(300 - 600, 320))[1])
        intake.end()
    assert verdicts[:LATE_RELEARN_CYCLES] == [LATE] * LATE_RELEARN_CYCLES
    assert verdicts[LATE_RELEARN_CYCLES:] == [FRESH, FRESH]
    assert intake.counters["latch_relearn"] == 1


def test_frames_taken_before_sync_are_late_once_per_drive():
    intake = _intake()
    intake.begin_early()
    assert intake.offer(1, SW_ENABLED, 0, 5, 0, running=False, early=True) == LATE
    assert intake.offer(1, SW_ENABLED, 0, 5, 0, running=False, early=True) == LATE
    assert intake.counters["late_tpdo"] == 1 and intake.late_seen == {1}


def test_lockstep_judges_nothing_late():
    intake = _intake(realtime=False)
    for k in range(10):
        _cycle(intake, k)
    assert _cycle(intake, 10, latency_us=(-700, 320)) == {1: FRESH, 2: FRESH}


# ----------------------------------------------------------------- supervisor
def _running_supervisor(loss_ms=20.0, hb_ms=400.0):
    safety = SafetyMachine()
    safety.go(Mode.READY)
    safety.go(Mode.RUNNING)
    gaps = []
    sup = Supervisor(NODES, safety, loss_ms, hb_ms, on_gap=gaps.append)
    return safety, sup, gaps


def _samples(nodes):
    from firmware_sim.intake import Sample

    return {n: Sample(SW_ENABLED, 0, 0, 0) for n in nodes}


def _run(sup, first_cycle, n_cycles, nodes, late=(), stale=(), period_ns=1_000_000):
    for k in range(first_cycle, first_cycle + n_cycles):
        t = k * period_ns
        sup.check(_samples(nodes), set(late), set(stale), t, 5_000 + t, k, now_ns=t)


@pytest.mark.parametrize("period_ms", [1.0, 2.0])
def test_a_gap_shorter_than_the_window_is_predicted_through_and_logged(period_ms):
    safety, sup, gaps = _running_supervisor(loss_ms=20.0)
    p = round(period_ms * 1e6)
    _run(sup, 0, 10, NODES, period_ns=p)
    missing = int(20.0 / period_ms)  # the loss after that many cycles is exactly the window: still no fault
    _run(sup, 10, missing, (2,), period_ns=p)
    _run(sup, 10 + missing, 5, NODES, period_ns=p)
    assert safety.mode == Mode.RUNNING
    assert len(gaps) == 1
    g = gaps[0]
    assert (g.node, g.cycles_predicted, g.cause) == (1, missing, MISSING)
    assert g.length_us == missing * period_ms * 1000
    assert g.t_ns == 5_000 + 10 * p  # the SYNC of the first cycle predicted through
    assert g.record() == {"t_ns": g.t_ns, "node": 1, "length_us": g.length_us, "cycles_predicted": missing,
                          "cause": "missing"}


def test_a_loss_longer_than_the_window_faults_at_the_first_cycle_past_it():
    safety, sup, gaps = _running_supervisor(loss_ms=20.0)
    _run(sup, 0, 10, NODES)
    _run(sup, 10, 20, (1,))
    assert safety.mode == Mode.RUNNING
    _run(sup, 30, 1, (1,))
    assert safety.mode == Mode.FAULT and safety.fault_cycle == 30
    assert safety.cause == "drive 2: no TPDO for 21.0 ms (21 cycles predicted; limit 20 ms)"
    sup.close_all()
    assert [(g.node, g.cycles_predicted, g.length_us) for g in gaps] == [(2, 21, 21_000)]


def test_stale_and_late_gaps_say_so_and_late_answers_do_not_keep_a_drive_alive():
    safety, sup, gaps = _running_supervisor(loss_ms=5.0)
    _run(sup, 0, 3, NODES)
    _run(sup, 3, 4, (2,), late=(1,))    # drive 1 answers late for 4 ms: predicted through, no fault
    assert safety.mode == Mode.RUNNING
    _run(sup, 7, 2, NODES)
    _run(sup, 9, 6, (2,), stale=(1,))
    assert safety.mode == Mode.FAULT and "stale TPDO" in safety.cause
    sup.close_all()
    assert [(g.cause, g.cycles_predicted) for g in gaps] == [(GAP_LATE, 4), (GAP_STALE, 6)]


def test_a_drive_answering_only_late_faults_after_the_window():
    # a late TPDO answers an earlier SYNC: no sample of this cycle, so a drive whose every answer
    # comes late has given no sample for as long as that lasts (5 ms window, 1 ms cycles: the 6th)
    safety, sup, _ = _running_supervisor(loss_ms=5.0)
    _run(sup, 0, 3, NODES)
    _run(sup, 3, 30, (2,), late=(1,))
    assert safety.mode == Mode.FAULT
    assert safety.cause == "drive 1: no TPDO in time (late ones only) for 6.0 ms (6 cycles predicted; limit 5 ms)"


def test_a_fault_bit_in_a_late_tpdo_faults():
    safety, sup, _ = _running_supervisor(loss_ms=50.0)
    _run(sup, 0, 3, NODES)
    sup.check(_samples((2,)), {1}, set(), 3_000_000, 3_005_000, 3, now_ns=3_000_000, late_fault={1})
    assert safety.mode == Mode.FAULT and safety.cause == "drive 1 statusword fault bit set (in a late TPDO)"


def test_a_cycle_limit_still_applies_when_asked():
    safety = SafetyMachine()
    safety.go(Mode.READY)
    safety.go(Mode.RUNNING)
    sup = Supervisor(NODES, safety, 1000.0, 400.0, missing_tpdo_limit=3)
    _run(sup, 0, 2, NODES)
    _run(sup, 2, 3, (2,))
    assert safety.cause == "drive 1: no TPDO for 3 consecutive cycles"


def test_heartbeat_lost_after_its_timeout():
    safety, sup, _ = _running_supervisor(hb_ms=400.0)
    sup.start_heartbeats(1)
    sup.check(_samples(NODES), set(), set(), 0, 0, 0, now_ns=400_000_001)
    assert safety.mode == Mode.RUNNING
    sup.heartbeat(1, 400_000_001)
    sup.check(_samples(NODES), set(), set(), 0, 0, 1, now_ns=400_000_002)
    assert safety.mode == Mode.FAULT and safety.cause.startswith("drive 2 heartbeat lost")


def test_reported_faults_and_the_fault_bit():
    safety, sup, _ = _running_supervisor()
    sup.report("EMCY 0x5000 from drive 2")
    sup.report("a second one is not the cause")
    _run(sup, 0, 1, NODES)
    assert safety.cause == "EMCY 0x5000 from drive 2"
    safety2, sup2, _ = _running_supervisor()
    from firmware_sim.intake import Sample

    sup2.check({1: Sample(SW_ENABLED, 0, 0, 0), 2: Sample(0x0208, 0, 0, 0)}, set(), set(), 0, 0, 7, 0)
    assert safety2.cause == "drive 2 statusword 0x0208: fault bit set" and safety2.fault_cycle == 7


def test_enable_walk_follows_cia402():
    safety = SafetyMachine()
    sup = Supervisor(NODES, safety, 20.0, 400.0)
    from firmware_sim.intake import Sample

    walk = []
    for sw in (0x0240, 0x0221, 0x0233, SW_ENABLED):  # switch on disabled → ready → switched on → enabled
        done = sup.walk_to_enabled({1: Sample(sw, 0, 0, 0), 2: Sample(sw, 0, 0, 0)})
        walk.append((sup.drives[1].controlword, done))
    assert walk == [(cia402.CMD_SHUTDOWN, False), (cia402.CMD_SWITCH_ON, False),
                    (cia402.CMD_ENABLE_OPERATION, False), (cia402.CMD_ENABLE_OPERATION, True)]
    # a drive in FAULT gets the fault-reset edge: the bit, then dropped, then again
    cws = [sup.drives[1].enable_step(Sample(0x0208, 0, 0, 0)) or sup.drives[1].controlword for _ in range(3)]
    assert cws[0] & cia402.CW_FAULT_RESET and cws[1] == 0 and cws[2] & cia402.CW_FAULT_RESET


def test_lockstep_heartbeat_is_lost_only_when_late_on_the_clock_and_in_bench_time():
    safety, sup, _ = _running_supervisor(hb_ms=400.0)
    ms = 1_000_000
    sup.start_heartbeats(1, 0)
    sup.check(_samples(NODES), set(), set(), 0, 0, 0, now_ns=900 * ms, bench_ns=100 * ms)    # a stalled plant
    sup.check(_samples(NODES), set(), set(), 0, 0, 1, now_ns=100 * ms, bench_ns=900 * ms)    # a fast bench
    assert safety.mode == Mode.RUNNING
    sup.heartbeat(1, 900 * ms, 900 * ms)
    sup.check(_samples(NODES), set(), set(), 0, 0, 2, now_ns=900 * ms, bench_ns=900 * ms)    # drive 2 stopped
    assert safety.mode == Mode.FAULT and safety.cause.startswith("drive 2 heartbeat lost")
