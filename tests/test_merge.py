"""Merging the parts of a run: the chunk-copying merge of closed parts (``runlog.reader.copy_merge``)
against mcap's own reader, and the re-encoding path that a cut-off part still takes.

The parts are written in process by the project's part writer with the producers' names of a
real run ("plant", "firmware"), with log times interleaved between them, so that every chunk of
one part overlaps chunks of the other in time."""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

from runlog.reader import copy_merge, merge_parts, read_part, read_topics
from runlog.schemas import REFERENCE
from runlog.writer import RunLog
from tools.bench.run import merge_run

ROOT = Path(__file__).resolve().parent.parent
N = 3000


def _write_part(path: Path, producer: str, offset: int) -> list[tuple[str, int, dict]]:
    """A part with two topics, messages at log times offset, offset + 2, …; what was written."""
    log = RunLog(path, producer, chunk_size=4096)
    ref = log.channel(f"/{producer}/ref", REFERENCE)
    written = []
    for i in range(N):
        t = offset + 2 * i
        msg = {"t": t, "x": float(i), "y": 0.0, "theta": 0.0, "v": 1.0, "omega": 0.5}
        log.write(ref, t, t, msg)
        written.append((f"/{producer}/ref", t, msg))
        if i % 500 == 0:
            log.log(t, "info", f"{producer} at {i}", topic=f"/{producer}/log")
        log.drain(8)
    log.metadata(producer, {"rate_hz": 500})
    log.close()
    return written


def _two_parts(tmp_path: Path, second: str = "firmware"):
    plant, other = tmp_path / "plant.mcap", tmp_path / f"{second}.mcap"
    written = _write_part(plant, "plant", 0) + _write_part(other, second, 1)
    return plant, other, written


def _mcap_messages(path: Path) -> list[tuple[str, int, bytes]]:
    with open(path, "rb") as fh:
        return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(fh).iter_messages(log_time_order=True)]


@pytest.mark.parametrize("second", ["firmware", "bench"])
def test_copy_merge_gives_every_message_in_log_time_order_to_mcaps_reader(tmp_path, second):
    """``second``: the firmware's part numbers its ids above the plant's (runlog.writer.ID_BASES),
    so both parts are copied byte for byte; a producer without a base ("bench") numbers them from 1
    as the plant does, and its chunks are renumbered."""
    plant, firmware, written = _two_parts(tmp_path, second)
    info = copy_merge([plant, firmware], tmp_path / "run.mcap")
    assert info is not None and info["messages"] == 2 * N + 2 * (N // 500)
    got = _mcap_messages(tmp_path / "run.mcap")
    refs = [(topic, t) for topic, t, _ in got if topic.endswith("/ref")]
    assert refs == sorted(((topic, t) for topic, t, _ in written), key=lambda e: e[1])  # 0, 1, 2, … alternate parts
    for ref in ("/plant/ref", f"/{second}/ref"):   # each message under its own part's (renumbered) channel
        assert [json.loads(d) for topic, _, d in got if topic == ref] == [m for tp, _, m in written if tp == ref]
    with open(tmp_path / "run.mcap", "rb") as fh:
        reader = make_reader(fh)
        s = reader.get_summary()
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert meta == {"plant": {"rate_hz": "500"}, second: {"rate_hz": "500"}}
    assert s.statistics.message_count == info["messages"] and s.statistics.chunk_count == len(s.chunk_indexes)
    assert {c.topic for c in s.channels.values()} == {"/plant/ref", "/plant/log", f"/{second}/ref", f"/{second}/log"}
    assert len(s.channels) == 4 and len(s.schemas) == len({c.schema_id for c in s.channels.values()})
    plant_channels = {c.id for c in s.channels.values() if c.topic.startswith("/plant")}
    of_plant = [bool(set(ci.message_index_offsets) & plant_channels) for ci in s.chunk_indexes]
    for part in (True, False):            # chunks in the order of their first message within each part …
        starts = [ci.message_start_time for ci, p in zip(s.chunk_indexes, of_plant) if p == part]
        assert starts == sorted(starts)
    for i, ci in enumerate(s.chunk_indexes):   # … a firmware chunk after every plant chunk that starts before it ends
        if not of_plant[i]:
            assert all(b.message_start_time > ci.message_end_time
                       for b, p in zip(s.chunk_indexes[i:], of_plant[i:]) if p)
    assert any(a.message_end_time > b.message_start_time for a, b in zip(s.chunk_indexes, s.chunk_indexes[1:]))
    # … and overlapping in time: the first part's compressed chunks are its own, byte for byte (its ids
    # are free); the second part's too where its ids are its own, else its chunks were renumbered
    plant_bytes, firmware_bytes = plant.read_bytes(), firmware.read_bytes()
    run_bytes = (tmp_path / "run.mcap").read_bytes()
    with open(plant, "rb") as fh:
        ci = make_reader(fh).get_summary().chunk_indexes[3]
    assert plant_bytes[ci.chunk_start_offset:ci.chunk_start_offset + ci.chunk_length] in run_bytes
    with open(firmware, "rb") as fh:
        fs = make_reader(fh).get_summary()
    shared = {c.id for c in fs.channels.values()} & {c.id for c in s.channels.values() if c.topic.startswith("/plant")}
    assert bool(shared) == (second == "bench")
    ci = fs.chunk_indexes[3]
    copied = firmware_bytes[ci.chunk_start_offset:ci.chunk_start_offset + ci.chunk_length] in run_bytes
    assert copied == (second == "firmware")


def test_copy_merge_reads_back_as_the_re_encoding_merge(tmp_path):
    plant, firmware, _ = _two_parts(tmp_path)
    copy_merge([plant, firmware], tmp_path / "copied.mcap")
    merge_parts([read_part(plant), read_part(firmware)], tmp_path / "encoded.mcap")
    assert _mcap_messages(tmp_path / "copied.mcap") == _mcap_messages(tmp_path / "encoded.mcap")
    topics = {"/plant/ref", "/firmware/log"}
    assert read_topics(tmp_path / "copied.mcap", topics)[0] == read_topics(tmp_path / "encoded.mcap", topics)[0]
    back = read_part(tmp_path / "copied.mcap")       # the project's sequential reader: the file is whole
    assert back.complete and len(back.messages) == 2 * N + 2 * (N // 500)


def test_a_cut_off_part_takes_the_re_encoding_path(tmp_path):
    script = ("import os, signal, sys\n"
              "from runlog.writer import RunLog\n"
              "from runlog.schemas import REFERENCE\n"
              "log = RunLog(sys.argv[1], 'firmware', chunk_size=4096)\n"
              "cid = log.channel('/reference', REFERENCE)\n"
              "for i in range(5000):\n"
              "    log.write(cid, 2 * i + 1, 0, {'t': i, 'x': 0.0, 'y': 0.0, 'theta': 0.0, 'v': 1.0, 'omega': 1.0})\n"
              "    log.drain(8)\n"
              "os.kill(os.getpid(), signal.SIGKILL)\n")
    killed = tmp_path / "firmware.mcap"
    r = subprocess.run([sys.executable, "-c", script, str(killed)], cwd=ROOT, timeout=60)
    assert r.returncode == -signal.SIGKILL
    plant = tmp_path / "plant.mcap"
    _write_part(plant, "plant", 0)
    assert copy_merge([plant, killed], tmp_path / "run.mcap") is None
    merge, recovered, parts = merge_run(tmp_path, [plant, killed])
    assert parts is not None and "firmware.mcap" in recovered and "cut off" in recovered["firmware.mcap"]
    kept = len(read_part(killed).messages)
    assert 4000 < kept < 5000 and merge["messages"] == N + N // 500 + kept
    times = [t for _, t, _ in _mcap_messages(tmp_path / "run.mcap")]
    assert times == sorted(times)
    os.remove(tmp_path / "run.mcap")
    merge, recovered, parts = merge_run(tmp_path, [plant, tmp_path / "firmware_never_written.mcap"])
    assert parts is not None and "no such file" in recovered["firmware_never_written.mcap"]


def _lockstep_part(path: Path, producer: str, chunk_size: int) -> None:
    """A part of a lockstep run: one shared topic, a message at each bench time 0, 1, 2, … (both
    parts log the same times) with its producer and its place in the part."""
    log = RunLog(path, producer, chunk_size=chunk_size)
    frames = log.channel("/can/frames", REFERENCE)
    for i in range(N):
        log.write(frames, i, i, {"t": i, "x": float(i), "y": 0.0, "theta": 0.0, "v": 1.0, "omega": 0.5,
                                 "producer": producer, "n": i})
        log.drain(8)
    log.close()


def test_messages_of_equal_log_time_are_in_part_order_for_every_reader(tmp_path):
    # the two parts of a lockstep run log the same bench times; their chunks end at different
    # messages, so a chunk of the second part starts inside one of the first. The merged run has ONE
    # order for ties — part order (as given to the merge), then order within the part — and mcap's
    # reader, the file order sorted by log time (read_topics), topics_of_parts and the re-encoding
    # merge all give it (file order by chunk start put the firmware's frames of a time first in
    # about half of the chunks)
    from runlog.reader import topics_of_parts

    plant, firmware = tmp_path / "plant.mcap", tmp_path / "firmware.mcap"
    _lockstep_part(plant, "plant", 4096)
    _lockstep_part(firmware, "firmware", 3000)
    wanted = [(t, producer) for t in range(N) for producer in ("plant", "firmware")]
    assert copy_merge([plant, firmware], tmp_path / "run.mcap") is not None
    merged, _ = read_topics(tmp_path / "run.mcap", {"/can/frames"})
    assert [(m["n"], m["producer"]) for m in merged["/can/frames"]] == wanted
    got = [json.loads(data) for _, _, data in _mcap_messages(tmp_path / "run.mcap")]
    assert [(m["n"], m["producer"]) for m in got] == wanted
    parts = topics_of_parts([read_part(plant), read_part(firmware)], {"/can/frames"})
    assert parts == merged
    merge_parts([read_part(plant), read_part(firmware)], tmp_path / "re_encoded.mcap")
    re_encoded, _ = read_topics(tmp_path / "re_encoded.mcap", {"/can/frames"})
    assert re_encoded == merged
    # and the other way round: the parts' order is the merge's, not the producers' names
    assert copy_merge([firmware, plant], tmp_path / "swapped.mcap") is not None
    swapped, _ = read_topics(tmp_path / "swapped.mcap", {"/can/frames"})
    assert [(m["n"], m["producer"]) for m in swapped["/can/frames"]] == [(t, p) for t, p0 in wanted[::2]
                                                                          for p in ("firmware", "plant")]
