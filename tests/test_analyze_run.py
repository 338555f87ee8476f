"""A run's MCAP read as the bench's post-run analysis reads it: chunks in time order whatever the
file's layout (two processes' chunks copied verbatim, overlapping in time; or the two part files
themselves), tracking metrics streamed over the whole run against ``compute_metrics``, and
lateness judged only in real time."""

import math

import numpy as np
import orjson
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from runlog.writer import stamp
from tools.analysis.formats.frames import FrameBatch
from tools.analysis.formats.mcap import McapFiles, McapStream
from tools.analysis.run import post_run, read_run
from tools.analysis.series import result_from_topics
from tools.analysis.synthlog import Bad, cia402_bus
from tools.analysis.wire import LOCKSTEP_LATE, WireAnalysis
from tools.scenario import scenario_from_dict
from tools.tracking.metrics import MetricsStream, compute_metrics
from tools.tracking.simulation import run_simulation

PLANT = ("/can/frames", "/plant/truth", "/plant/log")
FIRMWARE = ("/firmware/cycle", "/controller/state", "/reference", "/firmware/log")
METRIC_TOPICS = {"/plant/truth", "/controller/state", "/reference"}


def run_records(cycles: int, period_us: int = 1000, seed: int = 5) -> dict[str, list[tuple[int, dict]]]:
    """(log time, record) by topic of a made-up run: a CiA 402 bus (synthlog) and per cycle the
    firmware's cycle record, controller state and reference, the plant's truth; the plant's truth
    waits at t = 0 for a few cycles (the brake), as a real run's does."""
    rng = np.random.default_rng(seed)
    bus = cia402_bus(cycles, period_us=period_us, response_us=(100, 200), rpdo_after_us=500, seed=seed)
    out: dict[str, list[tuple[int, dict]]] = {t: [] for t in PLANT + FIRMWARE}
    for t_us, cid, dlc in zip(bus.t_us.tolist(), bus.can_id.tolist(), bus.dlc.tolist()):
        ns = t_us * 1000
        out["/can/frames"].append((ns, {"header": {"stamp": stamp(ns), "frame_id": "can"}, "id": cid,
                                        "is_rtr": False, "is_extended": False, "is_error": False, "dlc": dlc,
                                        "data": [0] * dlc, "direction": "rx", "source": "plant", "kind": ""}))
    dt = period_us * 1e-6
    hold = 4
    for k, s_us in enumerate(bus.sync_us.tolist()):
        ns = s_us * 1000
        t = k * dt
        x_r, y_r, th_r = math.sin(t), 1 - math.cos(t), t
        e = rng.normal(0, 0.05, 3) * math.exp(-t)
        x, y, th = x_r - float(e[0]), y_r - float(e[1]), th_r - float(e[2])
        v, w = 1 + float(rng.normal(0, 0.01)), 1 + float(rng.normal(0, 0.01))
        t_phys = max(0.0, (k - hold) * dt)
        out["/plant/truth"].append((ns + 20_000, {
            "t": t_phys, "x": x, "y": y, "theta": th, "v": v, "omega": w, "delta": rng.normal(0, 1, 2).tolist(),
            "sample_time_ns": ns + 20_000, "sync_arrival_ns": ns + 5_000, "actuation_latency_us": 640.0 + k % 7}))
        if k < hold:
            continue
        ts = (k - hold) * dt
        out["/firmware/cycle"].append((ns + 600_000, {
            "cycle": k, "sync_sent_ns": ns, "tpdo_rx_ns": [ns + 100_000, ns + 200_000], "rpdo_sent_ns": ns + 500_000,
            "compute_ns": 30_000 + k % 11, "wake_latency_ns": 0, "miss": False, "missing_tpdo": [],
            "sample_age_us": 400.0}))
        out["/controller/state"].append((ns + 600_000, {
            "t": ts, "e": e.tolist(), "k": (5 - rng.random(3) * t * 0.1).tolist(),
            "v_c": [1 + 0.1 * math.sin(3 * t), 1 + 0.1 * math.cos(2 * t)], "f_hat": rng.normal(0, 1, 2).tolist(),
            "tau": rng.normal(0, 3, 2).tolist(), "tau_q": [0.0, 0.0], "velocity": [v + 0.001, w - 0.001]}))
        out["/reference"].append((ns + 600_000, {"t": ts, "x": x_r, "y": y_r, "theta": th_r}))
        if k == hold:
            out["/firmware/log"].append((ns, {"level": 2, "message": "READY -> RUNNING"}))
    out["/plant/log"].append((int(bus.t_us[0]) * 1000, {"level": 4, "message": "a plant fault"}))
    return out


def write_mcap(path, records: dict, topics, interleave: bool, chunk_size: int = 8 * 1024) -> None:
    """``topics`` of ``records`` to ``path``: in log-time order (``interleave``), or topic group by
    topic group (the plant's topics for the whole run, then the firmware's: chunks overlap)."""
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        w.start()
        schema = w.register_schema("json", "jsonschema", b"{}")
        chans = {t: w.register_channel(t, "json", schema) for t in topics}
        groups = [topics] if interleave else [[t for t in topics if t in PLANT], [t for t in topics if t not in PLANT]]
        for group in groups:
            msgs = sorted(((ns, i, j, t, r) for i, t in enumerate(group) for j, (ns, r) in enumerate(records[t])),
                          key=lambda m: m[:3])
            for seq, (ns, _, _, t, r) in enumerate(msgs):
                w.add_message(chans[t], ns, orjson.dumps(r), ns, seq)
            w.flush()   # a chunk holds one group's messages, as a chunk copied from a part file does
        w.finish()


@pytest.fixture(scope="module")
def run_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("run")
    rec = run_records(1500)
    everything = list(PLANT + FIRMWARE)
    write_mcap(d / "ordered.mcap", rec, everything, interleave=True)
    write_mcap(d / "overlap.mcap", rec, everything, interleave=False)
    write_mcap(d / "plant.mcap", rec, list(PLANT), interleave=True)
    write_mcap(d / "firmware.mcap", rec, list(FIRMWARE), interleave=True)
    topics = {t: [r for _, r in sorted(rec[t], key=lambda x: x[0])] for t in METRIC_TOPICS}
    return d, compute_metrics(result_from_topics(topics))


def test_overlapping_chunks_are_read_in_time_order(run_files):
    d, _ = run_files
    with open(d / "overlap.mcap", "rb") as fh:
        starts = [c.message_start_time for c in make_reader(fh).get_summary().chunk_indexes]
    assert starts != sorted(starts)   # the layout under test: file order is not time order
    # the two processes' topics come interleaved chunk by chunk (the run lasts 1.5 s; a chunk ~10 ms)
    last, lags = {}, []
    for b in McapStream(d / "overlap.mcap", {"/can/frames", "/firmware/cycle"}):
        for t, items in b.items():
            assert items[0][0] >= last.get(t, 0)   # each topic in its writer's order
            last[t] = items[-1][0]
        if len(last) == 2:
            lags.append(abs(last["/can/frames"] - last["/firmware/cycle"]))
    assert len(lags) > 50 and max(lags) < 100_000_000
    # the same messages as the mcap package's reader, topic by topic, in its log-time order
    got: dict[str, list] = {}
    for b in McapFiles([d / "overlap.mcap"], set(PLANT + FIRMWARE)):
        for t, items in b.items():
            got.setdefault(t, []).extend(items)
    for t in ("/can/frames", "/plant/log", "/firmware/cycle", "/firmware/log"):
        with open(d / "ordered.mcap", "rb") as fh:
            want = [(m.log_time, m.data) for _, _, m in make_reader(fh).iter_messages(topics=[t], log_time_order=True)]
        assert got[t] == want, t


def test_a_run_gives_one_report_whatever_its_layout(run_files):
    d, want_metrics = run_files
    reports = {}
    for name, paths in (("ordered", ["ordered.mcap"]), ("overlap", ["overlap.mcap"]),
                        ("parts", ["plant.mcap", "firmware.mcap"]),
                        ("parts reversed", ["firmware.mcap", "plant.mcap"])):
        timing, metrics, topics = post_run([d / p for p in paths], lockstep_period_s=None)
        reports[name] = (timing, metrics)
        assert [r["message"] for r in topics["/plant/log"]] == ["a plant fault"]
        assert [r["message"] for r in topics["/firmware/log"]] == ["READY -> RUNNING"]
    base_t, _ = reports["ordered"]
    for name, (timing, metrics) in reports.items():
        assert timing == base_t, name
        assert metrics.keys() == want_metrics.keys()
        for k, v in want_metrics.items():   # streamed vs result_from_topics + compute_metrics over all records
            assert metrics[k] == pytest.approx(v, rel=1e-9, abs=1e-12), (name, k)
    # every cycle's truth found its controller sample (the velocity-estimate join) in every layout
    assert base_t["velocity_estimate_error"]["samples"] == 1500 - 4
    assert base_t["frames"] == len(cia402_bus(1500, period_us=1000, response_us=(100, 200), rpdo_after_us=500,
                                              seed=5).t_us)


def test_run_metrics_need_the_three_topics(run_files):
    d, _ = run_files
    run = read_run(d / "plant.mcap", metrics=True)
    assert run.metrics == {"error": "the run has no /controller/state messages: cannot compute tracking metrics"}
    assert post_run([d / "missing.mcap"])[1] == {
        "error": "the run has no /plant/truth messages: cannot compute tracking metrics"}


@pytest.fixture(scope="module")
def simulated():
    return run_simulation(scenario_from_dict({"simulation": {"duration": 2.0}}))


@settings(max_examples=15, deadline=None)
@given(st.lists(st.integers(1, 700), min_size=1, max_size=8))
def test_streamed_metrics_are_compute_metrics_in_any_blocks(simulated, cuts):
    data = simulated.data
    edges = np.unique(np.clip(np.cumsum(cuts), 0, len(data)))
    mstream = MetricsStream(simulated.scenario.model.mass, simulated.scenario.model.inertia, read_block=333)
    for block in np.split(data, edges):
        mstream.add(block)
    got, want = mstream.finish(), compute_metrics(simulated)
    for k, v in want.items():
        assert got[k] == pytest.approx(v, rel=1e-9, abs=1e-12), k


def test_streamed_metrics_of_tiny_runs(simulated):
    for n in (1, 2, 3):
        part = type(simulated)(simulated.scenario, simulated.data[:n])
        m = MetricsStream(part.scenario.model.mass, part.scenario.model.inertia)
        m.add(part.data)
        got, want = m.finish(), compute_metrics(part)
        for k, v in want.items():
            assert got[k] == pytest.approx(v, rel=1e-9, abs=1e-12), (n, k)


def test_late_tpdos_are_judged_in_real_time_only():
    bus = cia402_bus(4000, bad=Bad(2500, 3000, sync_jitter_us=400))   # as test_analyze_logs: late = known truth
    assert bus.late > 0
    batch = FrameBatch((bus.t_us * 1000).astype(np.int64), bus.can_id.astype(np.uint32), bus.dlc.astype(np.int16),
                       np.zeros(len(bus.t_us), np.uint8), np.zeros(len(bus.t_us), np.int16))
    reports = {}
    for name, period in (("realtime", None), ("lockstep", 2e-3)):
        wa = WireAnalysis(sync_period_s=period)
        wa.add(batch)
        acc = wa.finish()[0]
        reports[name] = (acc.report(), acc.timeline_rows(1e6))
    rt, rt_rows = reports["realtime"]
    assert rt["late_tpdos"] == bus.late and rt["late_tpdos_basis"] == "real time"
    assert sum(r["late_tpdos"] for r in rt_rows) == bus.late
    ls, ls_rows = reports["lockstep"]
    assert ls["late_tpdos"] is None and ls["late_tpdos_basis"] == LOCKSTEP_LATE == "lockstep: not applicable"
    assert all(r["late_tpdos"] is None for r in ls_rows)
    assert ls["missing_tpdos"] == rt["missing_tpdos"] == bus.missing   # missing answers are missing in both


def test_a_damaged_chunk_ends_the_read_there_and_says_so(run_files, tmp_path):
    d, _ = run_files
    whole = McapStream(d / "ordered.mcap", set())
    chunks = whole.plan()
    data = bytearray((d / "ordered.mcap").read_bytes())
    mid = chunks[len(chunks) // 2].offset
    data[mid + 60:mid + 300] = bytes(240)            # inside the compressed records of a middle chunk
    bad = tmp_path / "damaged.mcap"
    bad.write_bytes(bytes(data))
    run = read_run(bad)
    assert run.complete is False and run.error
    frames = run.timing.report()["frames"]
    assert 0 < frames < read_run(d / "ordered.mcap").timing.report()["frames"]


def test_the_collector_is_paused_while_a_run_is_read_and_restored_after(run_files, monkeypatch):
    """read_run streams with the cyclic collector off (its records are acyclic; reference counting
    frees them) and leaves the collector as it found it: on stays on, off stays off, also when the
    read raises."""
    import gc

    import tools.analysis.run as rs

    d, _ = run_files
    seen = []
    real = rs.RunTiming.add_frame_table

    def spy(self, table):
        seen.append(gc.isenabled())
        return real(self, table)

    monkeypatch.setattr(rs.RunTiming, "add_frame_table", spy)
    assert gc.isenabled()
    read_run(d / "ordered.mcap")
    assert seen and not any(seen)
    assert gc.isenabled()
    gc.disable()
    try:
        read_run(d / "ordered.mcap")
        assert not gc.isenabled()
    finally:
        gc.enable()

    def boom(self, table):
        raise RuntimeError("analysis failed")

    monkeypatch.setattr(rs.RunTiming, "add_frame_table", boom)
    with pytest.raises(RuntimeError, match="analysis failed"):
        read_run(d / "ordered.mcap")
    assert gc.isenabled()
