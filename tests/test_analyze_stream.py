"""Streaming analysis: fixed-resolution percentiles against exact ones, memory that does not grow
with the log, the chunk-by-chunk MCAP reader against the mcap package, and the firmware's
predicted gaps (/firmware/gap) in a run's report and timeline."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from runlog.schemas import CAN_FRAME
from runlog.writer import RunLog, stamp
from tools.analysis.analyze import analyze
from tools.analysis.formats.mcap import McapStream
from tools.analysis.histogram import LINEAR_LIMIT_NS, StreamHistogram
from tools.analysis.synthlog import cia402_bus, write_candump

ROOT = Path(__file__).resolve().parent.parent


def exact_q(v: np.ndarray, q: float) -> float:
    s = np.sort(v)
    return float(s[min(len(s) - 1, int(len(s) * q))])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(-200_000_000, 200_000_000), min_size=1, max_size=400), st.integers(1, 5))
def test_streaming_percentiles_match_exact_ones(values, splits):
    v = np.array(values, np.int64)
    h = StreamHistogram()
    for part in np.array_split(v, splits):   # fed in pieces: the same as at once
        h.add(part)
    assert h.n == len(v) and h.sum_ns == int(v.sum()) and (h.min_ns, h.max_ns) == (v.min(), v.max())
    for q in (0.5, 0.99, 0.999):
        got, want = h.quantiles_ns((q,))[0], exact_q(v, q)
        if abs(want) < LINEAR_LIMIT_NS:
            assert abs(got - want) <= 125     # half a 250 ns bin
        else:
            assert abs(got - want) <= abs(want) / 2048 + 1


def test_streaming_percentiles_on_a_realistic_series():
    rng = np.random.default_rng(7)
    v = np.concatenate((rng.normal(2_000_000, 30_000, 200_000), rng.exponential(300_000, 2_000) + 2_000_000))
    v = np.rint(v).astype(np.int64)
    h = StreamHistogram()
    h.add(v)
    st_ = h.stats()
    assert abs(st_["p99"] * 1000 - exact_q(v, 0.99)) <= 125 and abs(st_["p999"] * 1000 - exact_q(v, 0.999)) <= 125
    assert st_["mean"] == pytest.approx(v.mean() / 1000, abs=1e-9)


_PEAK = """
import sys, tracemalloc
import pyarrow as pa
from tools.analysis.formats import CanLogReader
from tools.analysis.wire import WireAnalysis
tracemalloc.start()
wa = WireAnalysis()
for b in CanLogReader(sys.argv[1], block_bytes=1 << 18):
    wa.add(b)
acc = wa.finish()[0]
rep = acc.report()
print(tracemalloc.get_traced_memory()[1], pa.default_memory_pool().max_memory(), rep["sync_period_us"]["n"])
"""


def test_memory_stays_flat_from_a_short_to_a_4x_longer_log(tmp_path):
    peaks = []
    for cycles in (10_000, 40_000):   # 50 k and 200 k lines: 7 and 27 blocks of 256 kB
        log = write_candump(tmp_path / f"{cycles}.log", [cia402_bus(cycles, seed=cycles)])
        r = subprocess.run([sys.executable, "-c", _PEAK, str(log)], cwd=ROOT, capture_output=True, text=True,
                           timeout=120)
        assert r.returncode == 0, r.stderr
        py_peak, arrow_peak, syncs = map(int, r.stdout.split())
        assert syncs == cycles - 1
        peaks.append(py_peak + arrow_peak)
    # numpy + Python (tracemalloc) and pyarrow's pool: the same within 15 %, although 4x the frames
    assert peaks[1] < 1.15 * peaks[0], peaks


def _run_mcap(path: Path, bus, gaps: list[dict]) -> None:
    """A run as the processes log it: the plant's /can/frames, the firmware's own copy, gaps."""
    log = RunLog(path, "test")
    frames = log.channel("/can/frames", CAN_FRAME)
    gap_ch = log.channel("/firmware/gap", {"title": "wmr_hil/Gap", "type": "object"})
    other = log.channel("/robot/pose", {"title": "foxglove.PoseInFrame", "type": "object"})
    gi = 0
    for t_us, cid, dlc in zip(bus.t_us.tolist(), bus.can_id.tolist(), bus.dlc.tolist()):
        ns = t_us * 1000
        for source in ("plant", "firmware"):
            log.write(frames, ns, ns, {"header": {"stamp": stamp(ns), "frame_id": "can"}, "id": cid, "is_rtr": False,
                                       "is_extended": False, "is_error": False, "dlc": dlc, "data": [0] * dlc,
                                       "direction": "rx", "source": source, "kind": ""})
        if cid == 0x080:
            log.write(other, ns, ns, {"pose": {"x": 0.0}})
        while gi < len(gaps) and gaps[gi]["t_ns"] <= ns:
            log.write(gap_ch, gaps[gi]["t_ns"], gaps[gi]["t_ns"], gaps[gi])
            gi += 1
        log.drain(64)
    log.close()


def test_mcap_run_with_predicted_gaps(tmp_path):
    bus = cia402_bus(3000, period_us=1000, response_us=(100, 200), rpdo_after_us=500)
    t0 = int(bus.t_us[0]) * 1000
    gaps = [{"t_ns": t0 + int(s * 1e9), "node": n, "length_us": length, "cycles_predicted": c, "cause": cause}
            for s, n, length, c, cause in ((0.2, 1, 3000.0, 3, "missing_tpdo"), (1.5, 2, 2000.0, 2, "missing_tpdo"),
                                           (1.6, 1, 9000.0, 9, "heartbeat"), (2.5, 1, 1000.0, 1, "late_tpdo"))]
    run = tmp_path / "run.mcap"
    _run_mcap(run, bus, gaps)
    # the chunk reader against the mcap package: the same messages of the topics asked for
    with open(run, "rb") as fh:
        want = [(m.log_time, m.data) for _, _, m in make_reader(fh).iter_messages(topics=["/firmware/gap"])]
    stream = McapStream(run, {"/firmware/gap"})
    got = [item for chunk in stream for item in chunk.get("/firmware/gap", [])]
    assert got == want and stream.complete and stream.counts["/can/frames"] == 2 * len(bus.t_us)
    out = tmp_path / "plots"
    doc = analyze(str(run), 1e6, str(out), None)
    t = doc["timing"]
    assert t["frames"] == len(bus.t_us)                 # the plant's view only
    periods = np.diff(bus.sync_us)
    assert t["sync_period_us"]["p99"] == pytest.approx(exact_q(periods, 0.99), abs=0.125)
    assert t["gaps"] == {"count": 4, "length_p50_us": pytest.approx(3000.0, abs=0.125), "length_max_us": 9000.0,
                         "cycles_predicted": 15, "by_cause": {"missing_tpdo": 2, "heartbeat": 1, "late_tpdo": 1},
                         "by_node": {"1": 3, "2": 1}}
    import pyarrow.parquet as pq

    tl = pq.read_table(out / "timeline.parquet").to_pylist()
    assert [(int(r["t_s"]), r["gaps"], r["gap_cycles_predicted"]) for r in tl] == [(0, 1, 3), (1, 2, 11), (2, 1, 1)]
    assert doc["topics"]["/robot/pose"] == 3000 and doc["metrics"] == {
        "error": "the run has no /plant/truth messages: cannot compute tracking metrics"}
    # the same frames as a candump log give the same wire report (one engine for both)
    log = write_candump(tmp_path / "same.log", [bus])
    tl_log = analyze(str(log), 1e6, None, None)["timing"]
    for key in ("sync_period_us", "sync_jitter_us", "tpdo_response_us", "rpdo_to_next_sync_us", "missing_tpdos"):
        assert tl_log[key] == t[key]
    r = subprocess.run([sys.executable, "-m", "tools.cli", "analyze", str(run), "--json", str(tmp_path / "r.json")],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "predicted gaps: 4" in r.stdout and "15 cycles predicted" in r.stdout
    assert json.loads((tmp_path / "r.json").read_text())["timing"]["gaps"]["count"] == 4


def test_cut_off_mcap_is_read_to_its_last_chunk(tmp_path):
    bus = cia402_bus(1500, period_us=1000)
    run = tmp_path / "run.mcap"
    _run_mcap(run, bus, [])
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(run.read_bytes()[: run.stat().st_size * 2 // 3])
    doc = analyze(str(cut), 1e6, None, None)
    assert doc["complete"] is False and doc["read_error"]
    assert 0 < doc["timing"]["frames"] < len(bus.t_us)
