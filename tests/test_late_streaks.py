"""Late streaks attributed to where the time went (tools/analysis/late.py): a hand-built log whose
frames have known times gives known legs and dominant legs; a streak broken by an on-time TPDO is
two; the list is capped, the count is not; a log without the kernel stamps gives what it can and
never a null; a real-time bench run's streaks are consistent with the firmware's own count."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from tools.analysis import late as late_mod
from tools.analysis.late import LateStreaks, fault_streak, streak_line
from tools.analysis.timing import run_timing

ROOT = Path(__file__).resolve().parents[1]
T0 = 1_000_000_000_000   # firmware SYNC of cycle 0 [ns]
P = 1_000_000            # 1 kHz
US = 1000


def frame(t: int, can_id: int, direction: str, kernel: int | None = None, held: int | None = None) -> dict:
    rec = {"header": {"stamp": {"sec": t // 10**9, "nsec": t % 10**9}, "frame_id": "can"}, "id": can_id,
           "is_rtr": False, "is_extended": False, "is_error": False, "dlc": 8, "data": [0] * 8,
           "direction": direction, "source": "plant", "kind": "x"}
    if kernel is not None:
        rec["kernel_rx_ns"] = kernel
    if held is not None:
        rec["held_ns"] = held
    return rec


def build(n_cycles: int, late_answers: dict[int, tuple[int, int, int, int, int]], reads: dict[int, list[int]],
          kernel: bool = True, held: dict[int, int] | None = None,
          tx_held: dict[int, int] | None = None) -> dict[str, list[dict]]:
    """A run of ``n_cycles``: drive 1 always on time; drive 2's answer to SYNC j takes the legs
    ``late_answers[j]`` = (SYNC transport, plant wake-up, compute, transport, firmware read) [µs]
    (on time otherwise: 10, 20, 60, 5, 15 µs), and then no fresh sample of cycle j; ``reads[k]``:
    the SYNCs whose late answers cycle k read. ``kernel=False``: no kernel stamps (an old log).
    ``held[j]``: of SYNC j's wake-up, how much [µs] the plant's wire held it (an injected delay);
    ``tx_held[j]``: of drive 2's compute for SYNC j, how much [µs] the wire held its TPDO."""
    frames, truth, cycles = [], [], []
    answers = {}
    for j in range(n_cycles):
        s = T0 + j * P
        st, wake, comp, tr, rd = late_answers.get(j, (10, 20, 60, 5, 15))
        a = s + st * US
        h = a + wake * US
        tx1, tx2 = h + 40 * US, h + comp * US
        krx = tx2 + tr * US
        answers[j] = (h, krx, krx + rd * US)
        held_ns = held[j] * US if held and j in held else None
        frames.append(frame(h, 0x080, "rx", a if kernel else None, held_ns))
        frames += [frame(tx1, 0x181, "tx"),
                   frame(tx2, 0x182, "tx", held=tx_held[j] * US if tx_held and j in tx_held else None)]
        truth.append({"t": j * 1e-3, "v": 0.0, "omega": 0.0, "sample_time_ns": h, "sync_arrival_ns": a if kernel else h,
                      "sync_counter": j % 240 + 1})
    for k in range(n_cycles):
        s = T0 + k * P
        late = []
        for j in reads.get(k, []):
            h, krx, rx = answers[j]
            e = {"node": 2, "rx_ns": rx, "stamp_us": (h // 1000) & 0xFFFF}
            if kernel:
                e["kernel_rx_ns"] = krx
            late.append(e)
        fresh2 = k not in late_answers
        c = {"cycle": k, "deadline_ns": s - 2000, "wake_ns": s - 1000, "sync_sent_ns": s,
             "tpdo_rx_ns": [s + 200 * US, answers[k][2] if fresh2 else None], "tpdo_stamp_us": [0, 0],
             "rpdo_sent_ns": s + 400 * US, "compute_ns": 50_000, "wake_latency_ns": 1000 + 1000 * (k == 4),
             "miss": False, "missing_tpdo": [] if fresh2 else [2]}
        if late:
            c["late_tpdo"] = late
        cycles.append(c)
    frames.sort(key=lambda r: r["header"]["stamp"]["sec"] * 10**9 + r["header"]["stamp"]["nsec"])
    return {"/can/frames": frames, "/plant/truth": truth, "/firmware/cycle": cycles}


# streak A: SYNCs 2-4 answered late by a slow plant wake-up; cycle 2 has nothing of drive 2 (no late
# cycle), cycles 3 and 4 read the answers to SYNCs 2 and 3, late only; cycle 5 is on time (SYNC 4's
# late answer beside its fresh one) and breaks the streak; cycle 6 has nothing again; streak B:
# cycles 7-9 read the late answers to SYNCs 6-8 (a slow firmware read), cycle 10 is on time again
LATE = {2: (10, 900, 100, 5, 20), 3: (10, 1100, 120, 5, 20), 4: (10, 950, 100, 5, 20),
        6: (12, 50, 80, 10, 1200), 7: (12, 50, 90, 10, 1300), 8: (12, 50, 70, 10, 1250), 9: (12, 50, 80, 10, 1250)}
READS = {3: [2], 4: [3], 5: [4], 7: [6], 8: [7], 9: [8], 10: [9]}


def test_legs_and_dominant_leg_of_a_hand_built_log():
    ls = run_timing(build(12, LATE, READS))["late_streaks"]
    assert ls["count"] == 2 and ls["listed"] == 2 and ls["late_cycles"] == 5   # 3, 4 and 7, 8, 9
    assert ls["late_cycles_by_drive"] == {"2": 5}
    a, b = ls["streaks"]
    assert (a["drive"], a["cycle"], a["cycles"], a["late_tpdos"], a["ended"]) == (2, 3, 2, 2, True)
    assert a["t_ns"] == T0 + 3 * P and a["t_s"] == pytest.approx(3e-3) and a["length_ms"] == pytest.approx(2.0)
    assert a["answers_from_cycle"] == 2
    # two late answers: the median is the upper one (v[n // 2]), as everywhere in the analysis
    legs = a["legs_us"]
    assert legs["sync_transport"] == {"p50": 10.0, "max": 10.0, "n": 2}
    assert legs["plant_wake_up"] == {"p50": 1100.0, "max": 1100.0, "n": 2}
    assert legs["plant_compute"] == {"p50": 120.0, "max": 120.0, "n": 2}
    assert legs["transport"]["p50"] == 5.0 and legs["firmware_read"]["max"] == 20.0
    assert a["response_us"] == {"p50": 10 + 1100 + 120 + 5 + 20.0, "max": 1255.0, "n": 2}
    assert a["dominant"] == "plant wake-up"
    assert a["firmware_wake_max_us"] == 2.0   # cycle 4 woke 2 µs late
    assert a["firmware_sync_to_rpdo_max_us"] == 400.0
    late_mod._host(a, 1e6)   # a stall budget of 1 ms: the plant's 1.1 ms wake-up is past it
    assert a["host_stalled"] and a["host_stall"] == "the plant took a SYNC in 1.1 ms after it arrived"
    late_mod._host(b, 1e6)
    assert b["host_stalled"] is False and "host_stall" not in b
    assert (b["cycle"], b["cycles"], b["answers_from_cycle"]) == (7, 3, 6)
    assert b["legs_us"]["firmware_read"] == {"p50": 1250.0, "max": 1300.0, "n": 3}
    assert b["legs_us"]["plant_compute"] == {"p50": 80.0, "max": 90.0, "n": 3}
    assert b["dominant"] == "firmware read" and ls["longest"] == b
    assert ls["by_dominant_leg"] == {"plant wake-up": 1, "firmware read": 1}
    # every late TPDO, the one beside a fresh sample too
    assert ls["late_tpdos"]["count"] == 7
    assert ls["late_tpdos"]["by_leg"] == {"plant wake-up": 3, "firmware read": 4}
    assert "null" not in json.dumps(ls)
    line = streak_line(a)
    assert line.startswith("late streak: drive 2 at 0.003 s, 2 cycle(s) (2.0 ms): plant wake-up")


def test_a_sync_the_plants_wire_held_is_an_injected_delay_not_the_hosts():
    """Of the first streak's 1.1 ms wake-ups, 1 ms was the plant's wire holding the SYNC (an injected
    RPDO-side latency): that is its own leg, the wake-up is the rest, and the streak is the
    injection's, not the host's."""
    ls = run_timing(build(12, LATE, READS, held={2: 1000, 3: 1000}))["late_streaks"]
    a, b = ls["streaks"]
    assert a["legs_us"]["injected_delay"] == {"p50": 1000.0, "max": 1000.0, "n": 2}
    assert a["legs_us"]["plant_wake_up"] == {"p50": 100.0, "max": 100.0, "n": 2}
    assert a["response_us"]["p50"] == 10 + 1100 + 120 + 5 + 20.0   # the legs still add up
    assert a["dominant"] == "injected delay" and b["dominant"] == "firmware read"
    assert not late_mod.host_made({"drive": 2, "leg": a["dominant"], "streak": a})
    assert late_mod.host_made({"drive": 2, "leg": b["dominant"], "streak": b})


def test_a_late_tpdo_the_modelled_bus_had_on_time_is_late_by_the_hosts_share():
    """Modelled time = the SYNC's hold + the TPDO's hold; on time on the modelled bus when within the
    firmware's TPDO wait (600 µs here). SYNC 2 held 700 µs: late on the model too; SYNC 3 held
    100 µs and its TPDO 400 µs: 500 µs, on time on the model; SYNC 4's TPDO held 650 µs: late on the
    model; SYNCs 6-9 not held at all (0 µs): late by the host alone. Host-late: SYNCs 3 and 6-9."""
    late = {**LATE, 2: (10, 900, 100, 5, 20), 3: (10, 300, 520, 5, 20), 4: (10, 200, 800, 5, 20)}
    recs = build(12, late, READS, held={2: 700, 3: 100}, tx_held={3: 400, 4: 650})
    lt = run_timing(recs, tpdo_budget_ns=600 * US)["late_streaks"]["late_tpdos"]
    assert lt["count"] == 7 and lt["modelled_us"]["n"] == 7 and lt["modelled_us"]["max"] == 700.0
    assert lt["budget_us"] == 600.0 and lt["host_late"] == 5
    # a wait of 800 µs has SYNC 2's (700) and SYNC 4's (650) on time as well
    assert run_timing(recs, tpdo_budget_ns=800 * US)["late_streaks"]["late_tpdos"]["host_late"] == 7
    assert "host_late" not in run_timing(recs)["late_streaks"]["late_tpdos"]   # no wait known: not judged


def test_a_copy_of_a_sample_used_and_a_tpdo_read_in_time_did_not_miss_their_cycle():
    """Late in the firmware's record but not on the wire: a second copy (a duplicated frame) of the
    answer whose first copy was drive 2's sample of SYNC 0, read after that cycle's wait; and the
    answer to SYNC 1, read inside the wait (at 110 µs of 350) but judged late by the latch gate.
    Neither has a modelled time nor counts as late by the host's share."""
    recs = build(12, LATE, READS)
    cycles = recs["/firmware/cycle"]
    truth = {r["sync_counter"] - 1: r["sample_time_ns"] for r in recs["/plant/truth"] if r["sync_counter"] <= 12}
    s0, s1 = cycles[0]["sync_sent_ns"], cycles[1]["sync_sent_ns"]
    cycles[0]["late_tpdo"] = [{"node": 2, "rx_ns": s0 + 500 * US, "kernel_rx_ns": s0 + 490 * US,
                               "stamp_us": (truth[0] // 1000) & 0xFFFF}]
    cycles[1]["late_tpdo"] = [{"node": 2, "rx_ns": s1 + 110 * US, "kernel_rx_ns": s1 + 95 * US,
                               "stamp_us": (truth[1] // 1000) & 0xFFFF}]
    cycles[1]["missing_tpdo"], cycles[1]["tpdo_rx_ns"] = [2], [cycles[1]["tpdo_rx_ns"][0], None]
    lt = run_timing(recs, tpdo_budget_ns=800 * US)["late_streaks"]["late_tpdos"]
    assert lt["count"] == 9 and lt["modelled_us"]["n"] == 7 and lt["host_late"] == 7


def test_the_fault_of_a_streak_many_others_followed_is_still_found():
    """The streak a FAULT came from is kept among each drive's longest, whatever number of short
    streaks came after it (the firmware goes on reading late answers while it stops)."""
    slow = (10, 1100, 120, 5, 20)
    late = {}
    for j in [*range(2, 82, 4), *range(110, 130, 4)]:   # one-cycle streaks: 20 before it (the listed
        late[j] = late[j + 1] = slow                     # ones), 5 after (more than each drive's last)
    late.update({j: slow for j in range(90, 102)})      # cycles 91 to 101 read late answers only
    reads = {j + 1: [j] for j in late}
    ls = run_timing(build(140, late, reads))["late_streaks"]
    assert ls["count"] == 26 and ls["listed"] == 20
    cause = "drive 2: no TPDO in time (late ones only) for 11.0 ms (11 cycles predicted; limit 10 ms)"
    f = fault_streak(ls, cause, 100)
    assert f is not None and (f["streak"]["cycle"], f["streak"]["cycles"]) == (91, 11)


def test_the_legs_add_up_to_the_response():
    seen = []

    class Seen(LateStreaks):
        def _summarise(self, st):
            seen.extend(st.entries)
            super()._summarise(st)

    e = Seen()
    recs = build(12, LATE, READS)
    fr = recs["/can/frames"]   # fed as the columns the MCAP path gives (kernel stamp -1: none)
    t = [f["header"]["stamp"]["sec"] * 10**9 + f["header"]["stamp"]["nsec"] for f in fr]
    e.add_plant_frames(t, [f["id"] for f in fr], [f["direction"] == "rx" for f in fr],
                       [f.get("kernel_rx_ns", -1) for f in fr])
    e.add_cycles(recs["/firmware/cycle"])
    e.add_truth(recs["/plant/truth"])   # after the cycles: attributed once the plant's side is in
    e.finish()
    assert e.tpdos == 7 and len(seen) == 5
    for entry in seen:
        assert set(entry["legs"]) == set(late_mod.LEGS) - {"injected_delay"}   # no SYNC held in this log
        assert sum(entry["legs"].values()) == entry["response"]
    assert sorted(entry["response"] for entry in seen) == sorted(
        1000 * sum(LATE[j]) for j in (2, 3, 6, 7, 8))


def test_a_tpdo_that_came_after_its_cycle_stopped_waiting_is_not_the_firmware_reads():
    """In the firmware's socket after its cycle's TPDO wait (at RPDO sent − compute, 350 µs here): the
    firmware read, however long, is its wait for the next look; the longest leg before it is named."""
    late = {2: (10, 300, 400, 5, 900), 3: (10, 300, 420, 5, 900)}
    ls = run_timing(build(6, late, {3: [2], 4: [3]}))["late_streaks"]
    (a,) = ls["streaks"]
    assert a["legs_us"]["firmware_read"]["p50"] == 900.0 and a["dominant"] == "plant compute"
    assert ls["late_tpdos"]["by_leg"] == {"plant compute": 2}


def test_a_streak_that_is_still_open_at_the_end():
    ls = run_timing(build(10, LATE, READS))["late_streaks"]   # cycles 7-9 late, the log ends
    b = ls["streaks"][-1]
    assert b["ended"] is False and b["cycles"] == 3 and b["length_ms"] == pytest.approx(3.0)
    assert "open at the end" in streak_line(b)


def test_the_list_is_capped_the_count_is_not(monkeypatch):
    monkeypatch.setattr(late_mod, "STREAKS_LISTED", 3)
    late, reads = {}, {}
    for j in range(1, 40, 3):   # 13 streaks of one cycle each: SYNCs j and j + 1 late, j + 2 on time
        late[j] = late[j + 1] = (10, 900, 100, 5, 20)
        reads[j + 1], reads[j + 2] = [j], [j + 1]
    ls = run_timing(build(45, late, reads))["late_streaks"]
    assert ls["count"] == 13 and ls["listed"] == 3 and len(ls["streaks"]) == 3
    assert [r["cycle"] for r in ls["streaks"]] == [2, 5, 8]
    assert ls["last_by_drive"]["2"]["cycle"] == 38 and ls["longest"]["cycle"] == 2
    assert ls["by_dominant_leg"] == {"plant wake-up": 13}


def test_an_old_log_without_kernel_stamps_leaves_those_legs_out():
    ls = run_timing(build(12, LATE, READS, kernel=False))["late_streaks"]
    a = ls["streaks"][0]
    # without the kernel stamps: only the plant's handling → its send is known, and the response
    assert set(a["legs_us"]) == {"plant_compute"}
    assert a["response_us"]["p50"] == 1255.0
    assert a["dominant"] == "plant compute"
    assert "null" not in json.dumps(ls)


def test_bad_or_missing_fields_are_skipped_never_null():
    recs = build(12, LATE, READS)
    recs["/firmware/cycle"][3]["late_tpdo"].append({"node": None, "rx_ns": "x"})   # not a late TPDO
    recs["/firmware/cycle"][4]["late_tpdo"][0].pop("stamp_us")   # no stamp: the drive's last TPDO sent
    del recs["/plant/truth"]   # no truth: no SYNC counter (the SYNC matched by time)
    ls = run_timing(recs)["late_streaks"]
    assert ls["count"] == 2 and ls["streaks"][0]["late_tpdos"] == 2
    assert ls["streaks"][0]["dominant"] == "plant wake-up"
    assert "null" not in json.dumps(ls)
    # no plant frames at all: only the firmware's own leg
    only_fw = {"/firmware/cycle": build(12, LATE, READS)["/firmware/cycle"]}
    ls = run_timing(only_fw)["late_streaks"]
    assert set(ls["streaks"][1]["legs_us"]) == {"firmware_read"} and "response_us" not in ls["streaks"][1]
    assert "null" not in json.dumps(ls)


def test_lockstep_has_no_late_streaks():
    assert "late_streaks" not in run_timing(build(12, LATE, READS), lockstep_period_s=1e-3)


def test_the_fault_names_its_leg():
    ls = run_timing(build(10, LATE, READS))["late_streaks"]
    cause = "drive 2: no TPDO in time (late ones only) for 22.0 ms (21 cycles predicted; limit 20 ms)"
    f = fault_streak(ls, cause, 9)
    assert f["drive"] == 2 and f["leg"] == "firmware read" and f["streak"]["cycle"] == 7
    assert fault_streak(ls, cause, 5) is None                      # not in a streak
    assert fault_streak(ls, "drive 2: no TPDO for 21.0 ms", 9) is None   # another cause
    assert fault_streak(ls, cause, None) is None


def test_the_campaigns_paths_know_the_legs():
    from tools.campaign import paths

    assert paths.LEG_NAMES == late_mod.LEG_NAMES
    for path in ("timing.late_streaks.count", "timing.late_streaks.late_cycles_by_drive.2",
                 "timing.late_streaks.by_dominant_leg.plant wake-up", "timing.late_streaks.longest.cycles",
                 "timing.late_streaks.late_tpdos.legs_us.plant_wake_up.p99", "firmware.late_only_cycles.1"):
        assert paths.check_metric_path(path) is None, path


def test_a_late_cycle_record_validates_against_its_schema():
    import jsonschema

    from runlog.schemas import FIRMWARE_CYCLE

    c = build(12, LATE, READS)["/firmware/cycle"][3]
    jsonschema.validate(c["late_tpdo"], FIRMWARE_CYCLE["properties"]["late_tpdo"])
    c["late_tpdo"][0].pop("kernel_rx_ns")   # optional
    jsonschema.validate(c["late_tpdo"], FIRMWARE_CYCLE["properties"]["late_tpdo"])
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate([{"node": 2}], FIRMWARE_CYCLE["properties"]["late_tpdo"])
    assert "late_tpdo" not in FIRMWARE_CYCLE["required"]


@pytest.mark.xdist_group("realtime")
def test_a_realtime_bench_runs_streaks_are_consistent(tmp_path):
    """Structure only, never timing: the streaks' cycles per drive are the firmware's own count of
    late-only cycles, each streak's legs add up to its response within rounding."""
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "tools.cli", "bench", "--mode", "realtime", "--transport",
                        "udp_multicast", "--quiet", "--duration", "2", "--rate", "500", "--out", str(out),
                        "--set", "injection.jitter_tx_us=600", "--set", "injection.jitter=exponential",
                        "--set", "firmware.tpdo_loss_ms=1000", "--set", "firmware.sync_watchdog_ms=1000"],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode in (0, 1), r.stdout + r.stderr
    s = json.loads((out / "summary.json").read_text())
    ls = s["timing"]["late_streaks"]
    assert "null" not in json.dumps(ls)
    fw_late = {str(k): v for k, v in s["firmware"]["late_only_cycles"].items() if v}
    assert ls["late_cycles_by_drive"] == fw_late
    assert sum(ls["late_cycles_by_drive"].values()) == ls["late_cycles"]
    assert ls["listed"] == min(ls["count"], late_mod.STREAKS_LISTED) == len(ls["streaks"])
    if ls["count"] <= late_mod.STREAKS_LISTED:
        assert sum(rec["cycles"] for rec in ls["streaks"]) == ls["late_cycles"]
    for rec in ls["streaks"]:
        assert rec["cycles"] >= 1 and rec["late_tpdos"] >= 1
        legs = rec["legs_us"]
        if set(legs) == set(late_mod.LEGS) and rec["late_tpdos"] == 1:
            assert math.isclose(sum(v["p50"] for v in legs.values()), rec["response_us"]["p50"], abs_tol=0.01)
        if legs:
            assert rec["dominant"] in late_mod.LEG_NAMES.values()
    for line in r.stdout.splitlines():
        if line.startswith("late streak:"):
            assert "drive" in line
