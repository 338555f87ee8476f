"""Property (issue 29): random frames of every kind (classic data, CAN FD, remote, error; standard
and extended ids; two interfaces), written by python-can's own writers (ASC, BLF, TRC, candump
-L), read back by the project's readers: the same frames, in order, by interface and kind, with
the same time stamps (relative to the first) to the format's resolution, as python-can's
``can.LogReader`` (the reference) reads from the same file."""

from __future__ import annotations

import tempfile
from pathlib import Path

import can
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tools.analysis.formats import CanLogReader
from tools.analysis.formats.frames import ERR, EXT, FD, RTR

FD_LENGTHS = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64]
WRITERS = {".asc": can.ASCWriter, ".blf": can.BLFWriter, ".trc": can.TRCWriter, ".log": can.CanutilsLogWriter}
RESOLUTION_NS = {".asc": 1000, ".blf": 1000, ".trc": 1000, ".log": 1000}   # µs text; BLF's ns through a float


@st.composite
def frames(draw):
    n = draw(st.integers(1, 40))
    out, t = [], 1_700_000_000.0
    for _ in range(n):
        t += draw(st.integers(0, 5000)) * 1e-6
        kind = draw(st.sampled_from(["data", "fd", "remote", "error"]))
        ext = draw(st.booleans())
        cid = draw(st.integers(0, (1 << 29) - 1 if ext else 0x7FF))
        ch = draw(st.integers(0, 1))
        if kind == "error":
            out.append(can.Message(timestamp=t, is_error_frame=True, channel=ch))
            continue
        if kind == "fd":
            data = bytes(draw(st.sampled_from(FD_LENGTHS[1:])))
            out.append(can.Message(timestamp=t, arbitration_id=cid, is_extended_id=ext, is_fd=True, data=data,
                                   bitrate_switch=draw(st.booleans()), channel=ch))
        elif kind == "remote":
            out.append(can.Message(timestamp=t, arbitration_id=cid, is_extended_id=ext, is_remote_frame=True,
                                   dlc=draw(st.integers(0, 8)), channel=ch))
        else:
            out.append(can.Message(timestamp=t, arbitration_id=cid, is_extended_id=ext,
                                   data=bytes(draw(st.integers(0, 8))), channel=ch))
    return out


def _kind(err, fd, rtr, ext) -> str:
    return "error" if err else ("fd-" if fd else "") + ("remote" if rtr else "data") + ("-x" if ext else "")


def _channel(suffix: str, name: str):
    """The reference's channel of one of our interface names."""
    if suffix in (".asc", ".blf"):
        return int(name[2:]) - 1      # ch1: python-can's channel 0
    if suffix == ".trc":
        return int(name[3:])          # bus1: python-can's channel 1
    return name                       # candump: the interface's name


def _roundtrip(msgs, suffix: str) -> None:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"r{suffix}"
        w = WRITERS[suffix](str(path))
        for m in msgs:
            w.on_message_received(m)
        w.stop()
        ref = list(can.LogReader(str(path)))
        r = CanLogReader(path, block_bytes=512)   # small blocks: several a file
        got = [(_channel(suffix, r.interfaces[b.iface[i]]), int(b.kind[i]), int(b.t_ns[i]))
               for b in r for i in range(len(b))]
    assert r.unreadable_lines == 0, r.first_unreadable_line
    assert len(got) == len(ref)
    if not ref:
        return
    want = [(None if m.is_error_frame and suffix == ".log" else m.channel,   # candump: python-can drops it
             _kind(m.is_error_frame, m.is_fd, m.is_remote_frame, m.is_extended_id)) for m in ref]
    assert [(None if k & ERR and suffix == ".log" else c, _kind(k & ERR, k & FD, k & RTR, k & EXT))
            for c, k, _ in got] == want
    t0, r0 = got[0][2], ref[0].timestamp
    worst = max(abs((t - t0) - round((m.timestamp - r0) * 1e9)) for (_, _, t), m in zip(got, ref))
    assert worst <= RESOLUTION_NS[suffix]


_SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@_SETTINGS
@given(frames())
def test_asc_written_by_python_can_reads_the_same(msgs):
    _roundtrip(msgs, ".asc")


@_SETTINGS
@given(frames())
def test_blf_written_by_python_can_reads_the_same(msgs):
    _roundtrip(msgs, ".blf")


@_SETTINGS
@given(frames())
def test_trc_written_by_python_can_reads_the_same(msgs):
    # python-can's TRC writer writes classic data frames only (it skips the other kinds)
    _roundtrip(msgs, ".trc")


@_SETTINGS
@given(frames())
def test_candump_written_by_python_can_reads_the_same(msgs):
    _roundtrip(msgs, ".log")
