"""Hand-written logs of each line kind (issue 29), one test a kind: the frames counted per
interface by kind (data, remote, error, FD; extended) are the ones written down here, and the same
python-can's ``can.LogReader`` (the reference) reads from the file."""

from __future__ import annotations

from collections import Counter

import pytest

from tools.analysis.formats import CanLogReader
from tools.analysis.formats.frames import ERR, EXT, FD, RTR


def _name(err: bool, fd: bool, rtr: bool, ext: bool) -> str:
    if err:
        return "error"
    return ("fd-" if fd else "") + ("remote" if rtr else "data") + ("-x" if ext else "")


def ours(path, block_bytes: int = 1 << 20) -> tuple[list[dict], CanLogReader]:
    """Counts by kind per interface (in order of first appearance) and the reader (its counters)."""
    r = CanLogReader(path, block_bytes=block_bytes)
    out: dict[int, Counter] = {}
    for b in r:
        for i in range(len(b)):
            k = int(b.kind[i])
            out.setdefault(int(b.iface[i]), Counter())[_name(k & ERR, k & FD, k & RTR, k & EXT)] += 1
    return [dict(out[i]) for i in sorted(out)], r


def reference(path) -> list[dict]:
    import can

    out: dict = {}
    for m in can.LogReader(str(path)):
        out.setdefault(m.channel, Counter())[_name(m.is_error_frame, m.is_fd, m.is_remote_frame,
                                                   m.is_extended_id)] += 1
    return [dict(c) for c in out.values()]


ASC_HEAD = ("date Wed Oct 12 10:11:12.123 am 2022\nbase hex  timestamps absolute\ninternal events logged\n"
            "// version 13.0.0\nBegin Triggerblock Wed Oct 12 10:11:12.123 am 2022\n   0.000000 Start of measurement\n")
ASC_TAIL = "End TriggerBlock\n"


def asc_case(tmp_path, body: str, want: list[dict], head: str = ASC_HEAD, name: str = "k.asc"):
    path = tmp_path / name
    path.write_text(head + body + ASC_TAIL)
    got, r = ours(path)
    assert got == want
    assert reference(path) == want
    assert r.unreadable_lines == 0, r.first_unreadable_line
    return r


DATA = "   0.010000 1  123             Rx   d 8 01 02 03 04 05 06 07 08  Length = 0 BitCount = 0 ID = 291\n"


def test_asc_data_frame(tmp_path):
    asc_case(tmp_path, DATA + "   0.011000 2  1ABCDEF0x       Tx   d 2 01 02\n", [{"data": 1}, {"data-x": 1}])


def test_asc_remote_frame_rx_r(tmp_path):
    asc_case(tmp_path, DATA + "   0.020000 1  124             Rx   r\n   0.021000 1  7FFx            Rx   r\n",
             [{"data": 1, "remote": 1, "remote-x": 1}])


def test_asc_remote_frame_tx_r_length_bitcount_id(tmp_path):
    asc_case(tmp_path, DATA + "   0.030000 1  125             Tx   r Length = 0 BitCount = 44 ID = 293\n"
             "   0.031000 1  126             Tx   r 8  Length = 0 BitCount = 44 ID = 294\n",
             [{"data": 1, "remote": 2}])


def test_asc_canfd_frame_with_message_name(tmp_path):
    asc_case(tmp_path, DATA + "   0.040000 CANFD   1 Rx        126  EngineData                       1 0 8  8 "
             "01 02 03 04 05 06 07 08   0    0      3000 0 0 0 0 0\n"
             "   0.041000 CANFD   2 Tx   1234567x  Msg_2  0 1 d 32 " + "00 " * 32 + "0 0 1000 0 0 0 0 0\n"
             "   0.042000 CANFD   2 Tx   127                                   1 1 f 64 " + "11 " * 64 + "\n",
             [{"data": 1, "fd-data": 1}, {"fd-data-x": 1, "fd-data": 1}])


def test_asc_canfd_remote_frame(tmp_path):
    asc_case(tmp_path, DATA + "   0.050000 CANFD   1 Rx        127                                   0 0 8  0"
             "   0    0      3000 0 0 0 0 0\n   0.051000 CANFD   1 Rx        128  Req  0 0 4  0 0 0 1000 0 0 0 0 0\n",
             [{"data": 1, "fd-remote": 2}])


def test_asc_canfd_error_frame(tmp_path):
    asc_case(tmp_path, DATA + "   0.060000 CANFD   1 Rx ErrorFrame                                   1 0 0 0 0 0 0\n"
             "   0.061000 CANFD   2 Tx ErrorFrame\n", [{"data": 1, "error": 1}, {"error": 1}])


def test_asc_classic_error_frame_with_fields(tmp_path):
    asc_case(tmp_path, DATA + "   0.070000 1  ErrorFrame ECC: 10100010\n"
             "   0.080000 1  ErrorFrame  Flags = 0x2 CodeExt = 0x20a2 Code = 0x82 ID = 0 DLC = 0 Position = 5\n"
             "   0.090000 1  ErrorFrame\n", [{"data": 1, "error": 3}])


def test_asc_header_base_dec_relative_timestamps(tmp_path):
    head = "date Wed Oct 12 10:11:12 2022\nbase dec  timestamps relative\nno internal events logged\n"
    r = asc_case(tmp_path, "   0.010000 1  291             Rx   d 8 1 2 3 4 5 6 7 8\n"
                 "   0.020000 1  536870911x      Rx   d 1 255\n", [{"data": 1, "data-x": 1}], head=head)
    assert r.interfaces == ["ch1"]


def test_asc_header_date_in_other_locales(tmp_path):
    for i, date in enumerate(("Mit Okt 12 10:11:12.123 vorm. 2022", "mer. déc. 12 10:11:12.123 2022",
                              "Wed Oct 12 10:11:12.123 PM 2022", "Do Mär 3 09:00:00 2022")):
        head = f"date {date}\nbase hex  timestamps absolute\n// a comment\ninternal events logged\n"
        asc_case(tmp_path, DATA, [{"data": 1}], head=head, name=f"d{i}.asc")


def test_asc_header_triggerblocks_comments_internal_events(tmp_path):
    body = (DATA + "// a comment between frames\nBegin   TriggerBlock Wed Oct 12 10:11:13 2022\n"
            "   0.100000 Start of measurement\n" + DATA.replace("0.010000", "0.110000") + "End Triggerblock\n"
            "begin triggerblock Wed Oct 12 10:11:14 2022\n" + DATA.replace("0.010000", "0.210000"))
    asc_case(tmp_path, body, [{"data": 3}])


def test_asc_bad_line_is_counted_and_skipped(tmp_path):
    path = tmp_path / "bad.asc"
    path.write_text(ASC_HEAD + DATA + "   0.0200 1  12G             Rx   d 8 zz\ngarbage \x00\xff line\n" + DATA)
    got, r = ours(path)
    assert got == [{"data": 2}] and (r.unreadable_lines, r.first_unreadable_line) == (2, 8)


@pytest.mark.parametrize("block_bytes", [256, 1 << 20])
def test_asc_every_kind_in_one_file_at_any_block_size(tmp_path, block_bytes):
    lines = [DATA, "   0.020000 1  124             Rx   r\n",
             "   0.030000 1  125             Tx   r Length = 0 BitCount = 44 ID = 293\n",
             "   0.040000 CANFD   2 Rx        126  EngineData  1 0 8  8 01 02 03 04 05 06 07 08\n",
             "   0.050000 CANFD   2 Rx        127  0 0 8  0 0 0 1000 0 0 0 0 0\n",
             "   0.060000 CANFD   1 Rx ErrorFrame\n",
             "   0.070000 2  ErrorFrame ECC: 10100010\n"]
    path = tmp_path / "all.asc"
    path.write_text(ASC_HEAD + "".join(lines * 20) + ASC_TAIL)
    want = [{"data": 20, "remote": 40, "error": 20}, {"fd-data": 20, "fd-remote": 20, "error": 20}]
    got, r = ours(path, block_bytes)
    assert got == want == reference(path) and r.unreadable_lines == 0


# ---------------------------------------------------------------- BLF: every CAN object type
def _blf_objects(path, container: int, repeat: int = 1) -> None:
    """A BLF log of each CAN object type python-can reads, through python-can's writer's object
    call: CAN_MESSAGE (1), CAN_MESSAGE2 (86), CAN_FD_MESSAGE (100), CAN_FD_MESSAGE_64 (101),
    CAN_ERROR_EXT (73); two channels."""
    import struct

    import can
    from can.io import blf

    w = can.BLFWriter(str(path), max_container_size=container)
    t = 1.0
    for _ in range(repeat):
        for ch in (1, 2):
            t += 1e-3
            w._add_object(blf.CAN_MESSAGE, blf.CAN_MSG_STRUCT.pack(ch, 0, 8, 0x181, b"\x01" * 8), t)
            w._add_object(blf.CAN_MESSAGE, blf.CAN_MSG_STRUCT.pack(ch, 0x80, 4, 0x181 | 0x80000000, b""), t)
            w._add_object(blf.CAN_MESSAGE2, blf.CAN_MSG_STRUCT.pack(ch, 0, 2, 0x701, b"\x05\x00") + bytes(8), t)
            w._add_object(blf.CAN_MESSAGE2, blf.CAN_MSG_STRUCT.pack(ch, 0x80, 0, 0x702, b""), t)
            w._add_object(blf.CAN_FD_MESSAGE, blf.CAN_FD_MSG_STRUCT.pack(ch, 0, 9, 0x281, 0, 0, 0x3, 12,
                                                                         b"\x02" * 12), t)
            w._add_object(blf.CAN_FD_MESSAGE, blf.CAN_FD_MSG_STRUCT.pack(ch, 0, 8, 0x282, 0, 0, 0, 8, b"\x02" * 8), t)
            for fdfl, n, cid in ((0x1000 | 0x2000, 64, 0x1234567 | 0x80000000), (0x1000 | 0x4000, 16, 0x301),
                                 (0x10, 0, 0x302)):   # FD+BRS extended, FD+ESI, a classic remote frame
                dlc = {64: 15, 16: 10, 0: 3}[n]
                w._add_object(blf.CAN_FD_MESSAGE_64, blf.CAN_FD_MSG_64_STRUCT.pack(
                    ch, dlc, n, 0, cid, 0, fdfl, 0, 0, 0, 0, 0, 0, 0, 0) + b"\x03" * n, t)
            w._add_object(blf.CAN_ERROR_EXT, blf.CAN_ERROR_EXT_STRUCT.pack(ch, 0, 0, 0, 0, 0, 0, 0, 0, b""), t)
            w._add_object(96, struct.pack("<LLL3xBLLL12x", 0, 0, 0, 0, 0, 0, 0), t)   # a marker: not a frame
    w.stop()


BLF_WANT = {"data": 3, "remote": 2, "remote-x": 1, "fd-data": 2, "fd-data-x": 1, "error": 1}


@pytest.mark.parametrize("container,block_bytes", [(200, 256), (128 * 1024, 1 << 20), (8 << 20, 1 << 14)])
def test_blf_every_can_object_type_in_containers_of_any_size(tmp_path, container, block_bytes):
    # containers of 200 bytes (objects split across them; python-can's writer drops objects at
    # less: its last flush writes one container), python-can's default, and one of 8 MB
    # (larger than a block): the same counts
    repeat = 20_000 if container > 1 << 20 else 3
    path = tmp_path / "objects.blf"
    _blf_objects(path, container, repeat)
    want = [{k: v * repeat for k, v in BLF_WANT.items()}] * 2
    got, r = ours(path, block_bytes)
    assert got == want
    if repeat < 100:
        assert reference(path) == want
    assert r.unreadable_lines == 0
