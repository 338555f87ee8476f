"""wmr-hil bench end to end, the merged MCAP, part recovery, analyze on runs and candump logs,
export round trips, bad input."""

import json
import random
import resource
import subprocess
import sys
from pathlib import Path

import can
import pytest
from mcap.reader import make_reader

from runlog.reader import merge_parts, read_part, read_topics, topics_of_parts
from tools.analysis.export import frames_from_log
from tools.analysis.timing import WireFrame, wire_timing
from tools.scenario import apply_override, scenario_from_dict
from tools.tracking.metrics import compute_metrics
from tools.tracking.simulation import run_simulation

ROOT = Path(__file__).resolve().parent.parent


def cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "tools.cli", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def lockstep_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    # a lockstep run equals the digital simulation while no TPDO wait times out; the default 0.1 s
    # wait is outlasted by a stalled process on a loaded host (then that cycle is predicted through)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    r = cli("bench", "--mode", "lockstep", "--rate", "1000", "--duration", "4", "--out", str(out), "--json",
            str(out / "s.json"), "--quiet", "--set", "firmware.lockstep_tpdo_timeout_s=2.0")
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    assert r.returncode == 0, r.stdout + r.stderr
    children = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
    (out / "children_cpu_s").write_text(repr(children))   # the command's CPU as the kernel counted it
    return out, json.loads((out / "s.json").read_text()), r.stdout


def test_the_summary_accounts_the_cpu_of_each_process(lockstep_run):
    """Each process's CPU time as it reported it; together no more than the kernel counted for the
    whole command (which also holds the launcher's start-up, before its account begins)."""
    out, summary, stdout = lockstep_run
    cpu = summary["cpu_s"]
    assert cpu["plant"] > 0 and cpu["firmware"] > 0 and cpu["launcher"] > 0
    assert cpu["total"] == pytest.approx(cpu["plant"] + cpu["firmware"] + cpu["launcher"], abs=1e-3)
    assert cpu["total"] <= float((out / "children_cpu_s").read_text()) + 0.02   # rusage's rounding
    for p in ("plant", "firmware"):
        assert summary[p]["cpu_s"]["user"] + summary[p]["cpu_s"]["system"] == pytest.approx(cpu[p], abs=1e-3)
    assert f"cpu: {cpu['total']:.2f} s (plant {cpu['plant']:.2f}, firmware {cpu['firmware']:.2f}" in stdout


def test_topics_of_the_parts_are_those_of_the_merged_run(lockstep_run):
    # the parts read record by record give the topics of the merged run (chunks copied or renumbered)
    out, _, _ = lockstep_run
    wanted = {"/plant/truth", "/controller/state", "/firmware/log", "/can/frames"}
    merged, _ = read_topics(out / "run.mcap", wanted)
    assert topics_of_parts([read_part(out / "plant.mcap"), read_part(out / "firmware.mcap")], wanted) == merged
    assert set(merged) == wanted


def test_bench_summary_matches_the_digital_simulation(lockstep_run):
    _out, summary, stdout = lockstep_run
    assert "udp_multicast on 239." in stdout and "hop limit 0" in stdout
    data = {}
    apply_override(data, "simulation.actuation_delay=0.001")
    apply_override(data, "simulation.duration=4.0")
    m_sim = compute_metrics(run_simulation(scenario_from_dict(data)))
    m = summary["metrics"]
    for key in ("iae", "final_gains", "observer_rms_vs_delta"):
        assert m[key] == pytest.approx(m_sim[key], rel=1e-6, abs=1e-9)
    for key in ("final_error_norm", "rms_error_tail", "settling_time_s", "max_abs_torque_nm"):
        assert m[key] == pytest.approx(m_sim[key], rel=1e-6, abs=1e-9)
    t = summary["timing"]
    assert t["cycles"] == summary["firmware"]["cycles"] and t["deadline_misses"] == 0
    assert t["bus_load"]["mean"] == pytest.approx(0.435, abs=0.01)   # lockstep: per 1 ms SYNC period
    assert summary["ok"] and summary["firmware"]["mode"] == "STOPPED"


def test_run_mcap_channels_counts_and_order(lockstep_run):
    out, summary, _ = lockstep_run
    with open(out / "run.mcap", "rb") as fh:
        reader = make_reader(fh)
        s = reader.get_summary()
        assert {ci.compression for ci in s.chunk_indexes} == {"zstd"}
        topics = {c.topic for c in s.channels.values()}
        assert {"/can/frames", "/firmware/cycle", "/controller/state", "/plant/truth", "/reference",
                "/robot/pose", "/reference/pose", "/tf", "/firmware/log", "/plant/log"} <= topics
        names = {s.schemas[c.schema_id].name for c in s.channels.values()}
        assert {"can_msgs/Frame", "foxglove.PoseInFrame", "foxglove.FrameTransform", "foxglove.Log",
                "wmr_hil/FirmwareCycle", "wmr_hil/PlantTruth"} <= names
        assert {sc.encoding for sc in s.schemas.values()} == {"jsonschema"}
        counts = {s.channels[c].topic: n for c, n in s.statistics.channel_message_counts.items()}
        last = {}
        for _, channel, msg in reader.iter_messages(log_time_order=False):
            assert msg.log_time >= last.get(channel.id, 0)   # monotonic per channel
            last[channel.id] = msg.log_time
    fw = summary["firmware"]
    assert counts["/firmware/cycle"] == fw["cycles"]
    assert counts["/controller/state"] == 4001             # t = 0 … 4 s at 1 kHz
    assert counts["/plant/truth"] == summary["plant"]["syncs"] == fw["cycles"]
    assert counts["/robot/pose"] == counts["/reference/pose"] == counts["/tf"]


def test_killed_part_is_readable_to_its_last_chunk(tmp_path):
    script = (
        "import os, signal, sys\n"
        "from runlog.writer import RunLog\n"
        "from runlog.schemas import REFERENCE\n"
        "log = RunLog(sys.argv[1], 'victim', chunk_size=4096)\n"
        "cid = log.channel('/reference', REFERENCE)\n"
        "for i in range(5000):\n"
        "    log.write(cid, i, i, {'t': i, 'x': 0.0, 'y': 0.0, 'theta': 0.0, 'v': 1.0, 'omega': 1.0})\n"
        "    log.drain(8)\n"
        "os.kill(os.getpid(), signal.SIGKILL)\n")
    part_path = tmp_path / "victim.mcap"
    r = subprocess.run([sys.executable, "-c", script, str(part_path)], cwd=ROOT, timeout=60)
    assert r.returncode == -9
    part = read_part(part_path)
    assert not part.complete
    assert 4000 < len(part.messages) < 5000                 # all complete chunks, not the open one
    assert [m.log_time for m in part.messages] == list(range(len(part.messages)))
    info = merge_parts([part], tmp_path / "run.mcap")
    assert info["parts"]["victim.mcap"]["complete"] is False
    assert info["parts"]["victim.mcap"]["messages"] == len(part.messages)
    r = cli("analyze", str(part_path))
    assert r.returncode == 0 and "cut off" in r.stdout


def test_realtime_run_analysis_is_consistent(tmp_path):
    # what is checked is the analysis, not this shared machine's timing: 500 Hz, late TPDOs tolerated,
    # and long loss and SYNC watchdog windows (a host stall of 20 ms faulted the run; the windows have
    # tests of their own)
    r = cli("bench", "--mode", "realtime", "--rate", "500", "--duration", "2", "--out", str(tmp_path), "--quiet",
            "--set", "firmware.missing_tpdo_limit=100", "--set", "firmware.tpdo_loss_ms=1000",
            "--set", "firmware.sync_watchdog_ms=1000", "--json", str(tmp_path / "s.json"))
    assert r.returncode == 0, r.stdout + r.stderr
    summary = json.loads((tmp_path / "s.json").read_text())
    topics, _ = read_topics(tmp_path / "run.mcap", {"/firmware/cycle"})
    cycles = topics["/firmware/cycle"]
    period = 2_000_000
    t = summary["timing"]
    assert t["cycles"] == len(cycles)
    assert t["deadline_misses"] == sum(c["rpdo_sent_ns"] > c["deadline_ns"] + period for c in cycles)
    assert t["wake_latency_us"]["max"] == max(c["wake_ns"] - c["deadline_ns"] for c in cycles) / 1000
    # overrun policy, whatever this machine's load: deadlines stay on the 2 ms grid, an overrun
    # skips whole periods (never a burst to catch up), and the firmware counts exactly those
    gaps = [b["deadline_ns"] - a["deadline_ns"] for a, b in zip(cycles, cycles[1:])]
    assert all(g >= period and g % period == 0 for g in gaps)
    assert summary["firmware"]["skipped"] == sum(g // period - 1 for g in gaps)
    # in real time the drive's sample stamps and the plant's physics time differ by µs: every
    # controller sample must still find its plant-truth record (a µs-exact join dropped most)
    from tools.analysis.series import result_from_topics

    full, _ = read_topics(tmp_path / "run.mcap", {"/controller/state", "/plant/truth", "/reference"})
    joined = result_from_topics(full).data
    assert len(joined) == len(full["/controller/state"]) > 0, _unjoined(full, set(joined[:, 0].tolist()))


def _unjoined(topics: dict, joined_t: set[float]) -> str:
    """Which controller samples found no plant-truth record, with what was near them: the failure's
    own account (on a loaded host it was 1 of 890 once, and the run's files were gone by then)."""
    import bisect

    truth_t = sorted({r["t"] for r in topics["/plant/truth"]})
    refs = {round(r["t"] * 1e6) for r in topics["/reference"]}
    states = topics["/controller/state"]
    out = []
    for i, s in enumerate(states):
        if s["t"] in joined_t:
            continue
        j = bisect.bisect_left(truth_t, s["t"])
        ref = "yes" if round(s["t"] * 1e6) in refs else "no"
        out.append(f"sample {i} of {len(states)} t={s['t']!r} reference={ref} "
                   f"truth near {truth_t[max(0, j - 2):j + 2]} previous t={states[i - 1]['t'] if i else None}")
    return "; ".join(out[:10])


def test_late_tpdos_never_pair_samples_of_different_syncs(tmp_path):
    # TPDOs delayed by 0…1.2 ms on a 2 ms period with a 1.2 ms budget: many miss their cycle. A late
    # one must not leave its drive one SYNC behind the other (as it did for good before the fix): both
    # drives latch at the same SYNC, so the two stamps of a cycle are equal
    r = cli("bench", "--mode", "realtime", "--rate", "500", "--duration", "2", "--out", str(tmp_path), "--quiet",
            "--set", "firmware.missing_tpdo_limit=100", "--set", "injection.jitter_tx_us=1200",
            # pairing is what is tested here: a long loss window, so that a streak of late answers on a
            # loaded host (no fresh sample for 20 ms) does not end the run (the window has its own tests),
            # nor a host stall of 20 ms the drives' SYNC watchdog (it has its own tests too)
            "--set", "firmware.tpdo_loss_ms=1000", "--set", "firmware.sync_watchdog_ms=1000",
            "--json", str(tmp_path / "s.json"))
    assert r.returncode == 0, r.stdout + r.stderr
    topics, _ = read_topics(tmp_path / "run.mcap", {"/firmware/cycle", "/firmware/log"})
    def logged(prefix):
        return next(r["timestamp"]["sec"] * 10**9 + r["timestamp"]["nsec"] for r in topics["/firmware/log"]
                    if r["message"].startswith(prefix))

    start, end = logged("READY -> RUNNING"), logged("RUNNING -> STOPPING")
    pairs = [c["tpdo_stamp_us"] for c in topics["/firmware/cycle"]
             if start < c["sync_sent_ns"] < end and None not in c["tpdo_stamp_us"]]
    assert len(pairs) >= 50
    # what separates the fix from the bug on a loaded host (the bug: one drive one SYNC behind the
    # other for good — 6–17 % of the pairs mismatched, in runs of 6–10). With the fix a mismatch is
    # rare and short: an answer whose own latch came ~¾ period late can pass once, and after a host
    # stall of the plant (seen: 66 ms, 33 cycles predicted, with the suite's other worker and a CPU
    # hog on the 2 CPUs) two in a row can pass while the gate relearns — so "never two in a row" is
    # not claimed: it does not hold on a loaded host. Measured with the fix: 0–3 mismatched in 185–835
    # pairs, runs of at most 2
    mismatched = [a != b for a, b in pairs]
    assert sum(mismatched) <= 0.02 * len(pairs)
    runs, run = [], 0
    for x in mismatched:
        run = run + 1 if x else 0
        runs.append(run)
    assert max(runs) < 6, max(runs)   # no drive left behind: shorter than the bug's shortest run
    summary = json.loads((tmp_path / "s.json").read_text())
    assert summary["firmware"]["late_tpdo"] > 0   # the late ones were seen, counted, and not used


def _synthetic_log(path: Path, seed=3, n=3000):
    rng = random.Random(seed)
    writer = can.CanutilsLogWriter(str(path), channel="can0")
    t = 1000.0
    for _ in range(n):
        t_sync = t + rng.uniform(0.0, 200e-6)   # known jitter: uniform 0…200 µs on a 1 ms grid
        writer.on_message_received(can.Message(timestamp=t_sync, arbitration_id=0x80, data=b"\x01",
                                               is_extended_id=False))
        for node, resp in ((1, 150e-6), (2, 300e-6)):
            writer.on_message_received(can.Message(timestamp=t_sync + resp, arbitration_id=0x180 + node,
                                                   data=bytes(8), is_extended_id=False))
        t += 1e-3
    writer.on_message_received(can.Message(timestamp=t, arbitration_id=0x123, data=b"\x00", is_extended_id=False))
    writer.stop()


def test_candump_analysis_recovers_the_injected_jitter(tmp_path):
    log = tmp_path / "bus.log"
    _synthetic_log(log)
    r = cli("analyze", str(log), "--json", str(tmp_path / "a.json"))
    assert r.returncode == 0, r.stderr
    t = json.loads((tmp_path / "a.json").read_text())["timing"]
    sp = t["sync_period_us"]
    assert sp["mean"] == pytest.approx(1000.0, abs=1.0)
    # the difference of two U(0, 200) delays spans −200…+200 µs around the 1000 µs grid
    assert 800 <= sp["min"] < 820 and 1180 < sp["max"] <= 1200
    assert t["tpdo_response_us"]["1"]["p50"] == pytest.approx(150, abs=1)
    assert t["tpdo_response_us"]["2"]["p50"] == pytest.approx(300, abs=1)
    assert t["unknown_ids"] == {"0x123": 1}


def test_candump_with_garbage_lines(tmp_path):
    log = tmp_path / "bus.log"
    _synthetic_log(log, n=100)
    with open(log, "a") as fh:
        fh.write("this is not a frame\n(12.5) can0 XYZ#zz\n")
    frames, bad = frames_from_log(log)
    assert bad == 2 and len(frames) == 301
    r = cli("analyze", str(log))
    assert r.returncode == 0 and "Traceback" not in r.stderr


@pytest.mark.parametrize("fmt", ["candump", "asc", "blf"])
def test_export_round_trip(lockstep_run, tmp_path, fmt):
    out, _, _ = lockstep_run
    target = tmp_path / ("frames" + {"candump": ".log", "asc": ".asc", "blf": ".blf"}[fmt])
    r = cli("export", str(out / "run.mcap"), "--format", fmt, "-o", str(target))
    assert r.returncode == 0, r.stderr
    topics, _ = read_topics(out / "run.mcap", {"/can/frames"})
    mine = [(f["id"], bytes(f["data"])) for f in topics["/can/frames"] if f["source"] == "plant"]
    back = [(m.arbitration_id, bytes(m.data)) for m in can.LogReader(str(target))]
    assert back == mine


def test_bad_inputs_give_one_line(tmp_path, lockstep_run):
    out, _, _ = lockstep_run
    half = tmp_path / "half.mcap"
    data = (out / "run.mcap").read_bytes()
    half.write_bytes(data[: len(data) // 2])
    r = cli("analyze", str(half), "--json", str(tmp_path / "h.json"))
    assert r.returncode == 0 and "cut off" in r.stdout
    doc = json.loads((tmp_path / "h.json").read_text())
    assert doc["complete"] is False and doc["timing"]["frames"] > 0
    garbage = tmp_path / "g.mcap"
    garbage.write_bytes(b"hello")
    r = cli("analyze", str(garbage))
    assert r.returncode == 2 and r.stderr.strip() == f"wmr-hil analyze: {garbage}: not an MCAP file (bad magic)"
    plant_only = tmp_path / "plant_only.mcap"
    merge_parts([read_part(out / "plant.mcap")], plant_only)
    r = cli("analyze", str(plant_only), "--json", str(tmp_path / "p.json"))
    doc = json.loads((tmp_path / "p.json").read_text())
    assert r.returncode == 0 and "/firmware/cycle" in doc["missing_topics"]
    assert doc["metrics"] == {"error": "the run has no /controller/state messages: cannot compute tracking metrics"}
    r = cli("plot", str(plant_only))
    assert r.returncode == 2 and "no /controller/state" in r.stderr


def test_wire_timing_of_nothing():
    t = wire_timing([WireFrame(0, 0x80, 1)])
    assert t["sync_period_us"] is None and t["bus_load"]["mean"] is None
