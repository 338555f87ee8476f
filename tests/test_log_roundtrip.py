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


# ---------------------------------------------------------------- never a crash on a bad line
def _seed_logs() -> dict[str, bytes]:
    from test_log_kinds import ASC_HEAD, DATA, HUMAN, TRC_21

    return {".asc": (ASC_HEAD + DATA * 3 + "   0.040000 CANFD   1 Rx   126  Name  1 0 8  8 01 02 03 04 05 06 07 08\n"
                     "   0.060000 CANFD   1 Rx ErrorFrame\n   0.070000 1  124   Rx   r\n").encode(),
            ".trc": TRC_21.encode(), ".log": HUMAN.encode(),
            ".log ": b"(1700000000.000100) can0 181#0011223344556677\n(1700000000.000300) can0 123#R\n",
            ".trc ": b";$FILEVERSION=1.3\n     1)        17535.4 1  Tx    00000100 -  8    00 00 00 00 00 00 00 00\n"}


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(sorted(_seed_logs())), st.randoms(use_true_random=False),
       st.sampled_from(["plain", "gz", "gz cut", "zst cut"]), st.sampled_from([64, 1 << 20]))
def test_a_mutated_log_is_read_without_a_crash(fmt, rnd, packing, block_bytes):
    # lines mutated at random (bytes changed, dropped, inserted; garbage appended), maybe
    # compressed and cut: the reader counts and skips what it cannot read, and never raises
    # anything but LogReadError (a file that is no log of a known format)
    import gzip

    import zstandard
    from test_log_kinds import _mutate

    from tools.analysis.formats import LogReadError

    lines = _seed_logs()[fmt].splitlines(keepends=True) * rnd.randrange(1, 20)
    data = b"".join(_mutate(x, rnd) if rnd.random() < 0.4 else x for x in lines)
    if rnd.random() < 0.2:
        data += bytes(rnd.randrange(256) for _ in range(rnd.randrange(100)))
    if packing != "plain":
        data = gzip.compress(data) if packing.startswith("gz") else zstandard.ZstdCompressor().compress(data)
        if packing.endswith("cut"):
            data = data[:rnd.randrange(1, len(data) + 1)]
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"m{fmt.strip()}"
        path.write_bytes(data)
        try:
            r = CanLogReader(path, block_bytes=block_bytes)
            frames = sum(len(b) for b in r)
        except LogReadError:
            return
    assert frames + r.unreadable_lines <= r.lines + 1   # + 1: a broken compressed stream
