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


@pytest.mark.parametrize("container,block_bytes", [(200, 256), (128 * 1024, 1 << 20), (4 << 20, 1 << 14)])
def test_blf_every_can_object_type_in_containers_of_any_size(tmp_path, container, block_bytes):
    # containers of 200 bytes (objects split across them; python-can's writer drops objects at
    # less: its last flush writes one container), python-can's default, and of 4 MB
    # (larger than a block): the same counts
    repeat = 6000 if container > 1 << 20 else 3
    path = tmp_path / "objects.blf"
    _blf_objects(path, container, repeat)
    want = [{k: v * repeat for k, v in BLF_WANT.items()}] * 2
    got, r = ours(path, block_bytes)
    assert got == want
    if repeat < 100:
        assert reference(path) == want
    assert r.unreadable_lines == 0


# ---------------------------------------------------------------- PEAK TRC, each file version
TRC_START = ";$STARTTIME=44548.6028595139\n"   # 2021-12-18 14:28:07.062 UTC


def trc_case(tmp_path, text: str, want: list[dict], name: str, ref: bool = True):
    path = tmp_path / name
    path.write_bytes(text.replace("\n", "\r\n").encode())   # PEAK's tools (and python-can's writer) write CRLF
    got, r = ours(path)
    assert r.format == "trc" and got == want
    if ref:
        assert reference(path) == want
    assert r.unreadable_lines == 0, r.first_unreadable_line
    return r


def test_trc_1_0(tmp_path):
    text = (";##########\n;   Start time: 18.12.2021 14:28:07.062\n;----+- ---+--- ----+--- + -+ -- --\n"
            "     1)      1841  0001  8  00 00 00 00 00 00 00 00\n     2)      1851  00000300  4  01 02 03 04\n"
            "     3)      1861  FFFFFFFF  4  00 00 00 04  BUSLIGHT\n     4)      1871  0100  4  RTR\n")
    r = trc_case(tmp_path, text, [{"data": 1, "data-x": 1, "remote": 1}], "v10.trc")
    assert r.interfaces == ["bus1"] and r.start_ns is None


def test_trc_1_1(tmp_path):
    text = (";$FILEVERSION=1.1\n" + TRC_START + ";   Message Number\n;---+--   ----+----  --+--  ----+---  +  -+ --\n"
            "     1)     17535.4  Tx     00000100  8  00 00 00 00 00 00 00 00 \n"
            "     2)     17540.3  Warng  FFFFFFFF  4  00 00 00 08  BUSHEAVY \n"
            "     3)     17545.0  Rx         0101  2  01 02\n     4)     17546.0  Rx         0102  4  RTR\n")
    r = trc_case(tmp_path, text, [{"data-x": 1, "data": 1, "remote": 1}], "v11.trc")
    assert abs(r.start_ns - 1639837687062_000_000) < 1_000_000   # ;$STARTTIME: 2021-12-18 14:28:07.062 UTC


def test_trc_1_2(tmp_path):
    # python-can reads 1.2 as 1.0 (no bus column): the counts written down here only
    text = (";$FILEVERSION=1.2\n" + TRC_START + ";---+-- ------+------ +- --+-- ----+--- +- -+ --\n"
            "     1)        17535.4 1  Tx    00000100  8  00 00 00 00 00 00 00 00\n"
            "     2)        17536.4 2  Rx        0181  8  00 00 00 00 00 00 00 00\n"
            "     3)        17537.4 2  Rx        0182  3  RTR\n"
            "     4)        17538.4 1  Warng FFFFFFFF 4 00 00 00 08\n")
    r = trc_case(tmp_path, text, [{"data-x": 1}, {"data": 1, "remote": 1}], "v12.trc", ref=False)
    assert r.interfaces == ["bus1", "bus2"]


def test_trc_1_3(tmp_path):
    text = (";$FILEVERSION=1.3\n" + TRC_START + ";---+-- ------+------ +- --+-- ----+--- +- -+-- -+ --\n"
            "     1)        17535.4 1  Tx    00000100 -  8    00 00 00 00 00 00 00 00\n"
            "     2)        17536.4 2  Rx        0181 -  8    00 00 00 00 00 00 00 00\n"
            "     3)        17537.4 2  Rx        0182 -  3    RTR\n")
    trc_case(tmp_path, text, [{"data-x": 1}, {"data": 1, "remote": 1}], "v13.trc")


def test_trc_2_0(tmp_path):
    text = (";$FILEVERSION=2.0\n" + TRC_START + ";$COLUMNS=N,O,T,I,d,l,D\n"
            ";---+-- ------+------ +- --+----- +- +- +- --\n"
            "      1     17535.400 DT 00000100 Tx 8  00 00 00 00 00 00 00 00\n"
            "      2     17540.300 ST          Rx    00 00 00 08\n"
            "      3     17541.300 FD     0201 Rx 12 00 00 00 00 00 00 00 00 01 02 03 04\n"
            "      4     17542.300 RR     0202 Rx 2\n")
    trc_case(tmp_path, text, [{"data-x": 1, "fd-data": 1, "remote": 1}], "v20.trc")


TRC_21 = (";$FILEVERSION=2.1\n" + TRC_START + ";$COLUMNS=N,O,T,B,I,d,R,L,D\n"
          ";---+-- ------+------ +- +- --+----- +- +- +--- +- -- -- -- -- -- -- --\n"
          "      1      1000.001 DT  1     0181 Rx -  8    00 11 22 33 44 55 66 77\n"
          "      2      1000.002 DT  2  1234567 Tx -  2    01 02\n"
          "      3      1000.003 RR  1     0601 Rx -  8\n"
          "      4      1000.004 FD  2     0281 Rx -  9    " + "00 " * 12 + "\n"
          "      5      1000.005 FB  2     0282 Rx -  15   " + "01 " * 64 + "\n"
          "      6      1000.006 FE  1  1ABCDEF Rx -  10   " + "02 " * 16 + "\n"
          "      7      1000.007 BI  1     0283 Rx -  8    " + "03 " * 8 + "\n"
          "      8      1000.008 ST  1          Rx -  4    00 00 00 08\n"
          "      9      1000.009 EC  1          Rx -  2    00 10\n"
          "     10      1000.010 EV  1  Trigger\n")


def test_trc_2_1(tmp_path):
    r = trc_case(tmp_path, TRC_21, [{"data": 1, "remote": 1, "fd-data-x": 1, "fd-data": 1},
                                    {"data-x": 1, "fd-data": 2}], "v21.trc")
    assert r.interfaces == ["bus1", "bus2"] and abs(r.start_ns - 1639837687062_000_000) < 1_000_000


def test_trc_2_1_error_frame(tmp_path):
    # python-can skips ER lines: counted here as error frames (the counts written down here)
    text = TRC_21 + "     11      1000.011 ER  2        - Rx -  5    04 00 02 00 00\n"
    trc_case(tmp_path, text, [{"data": 1, "remote": 1, "fd-data-x": 1, "fd-data": 1},
                              {"data-x": 1, "fd-data": 2, "error": 1}], "er.trc", ref=False)


def test_trc_bad_line_is_counted_and_skipped(tmp_path):
    path = tmp_path / "bad.trc"
    path.write_text(TRC_21 + "     11      1000.0x1 DT  1     0181 Rx -  8    00\nnonsense\n")
    got, r = ours(path)
    assert sum(sum(c.values()) for c in got) == 7 and (r.unreadable_lines, r.first_unreadable_line) == (2, 15)


# ---------------------------------------------------------------- candump -L and candump's own output
def test_candump_l_every_line_kind(tmp_path):
    path = tmp_path / "l.log"
    path.write_text("(1700000000.000100) can0 181#0011223344556677\n(1700000000.000200) can1 1ABCDEF0#0102\n"
                    "(1700000000.000300) can0 123#R\n(1700000000.000400) can0 123#R4\n"
                    "(1700000000.000500) can1 281##1" + "00" * 12 + "\n(1700000000.000600) can1 12345678##3" + "11" * 64
                    + "\n(1700000000.000700) can0 20000080#0000000000000000\n(1700000000.000800) can0 701#05 R\n")
    want = [{"data": 2, "remote": 2, "error": 1}, {"data-x": 1, "fd-data": 1, "fd-data-x": 1}]
    got, r = ours(path)
    assert got == want and r.unreadable_lines == 0
    # python-can's canutils reader gives an error frame no channel: its counts by kind, all interfaces
    assert sum(map(Counter, reference(path)), Counter()) == sum(map(Counter, want), Counter())


HUMAN = ("  can0  181   [8]  00 11 22 33 44 55 66 77\n  can1  1ABCDEF0   [2]  01 02\n"
         "  can0  123   [4]  remote request\n  can0  20000080   [8]  00 00 00 00 00 00 00 00   ERRORFRAME\n"
         "  can1  281  [12]  00 00 00 00 00 00 00 00 00 00 00 00\n  can0  701   [1]  05\n")
HUMAN_WANT = [{"data": 2, "remote": 1, "error": 1}, {"data-x": 1, "fd-data": 1}]


def _human(tmp_path, stamps: list[str] | None, name: str):
    lines = HUMAN.splitlines(keepends=True)
    text = "".join(f" ({s}) {line}" for s, line in zip(stamps, lines)) if stamps else "".join(lines)
    path = tmp_path / name
    path.write_text(text)
    got, r = ours(path)
    assert got == HUMAN_WANT and r.unreadable_lines == 0
    r = CanLogReader(path)
    return r, [int(t) for b in r for t in b.t_ns]


def test_candump_human_ta(tmp_path):
    r, t = _human(tmp_path, [f"1700000000.{k:06d}" for k in range(0, 600, 100)], "ta.log")
    assert r.timestamps == "absolute" and t == [1700000000_000_000_000 + k * 100_000 for k in range(6)]


def test_candump_human_t_a_date(tmp_path):
    # candump -tA: the date and time of day (2024-01-31 12:00:00 is 1706702400 s after the epoch)
    r, t = _human(tmp_path, [f"2024-01-31 12:00:00.{k:06d}" for k in range(0, 600, 100)], "tA.log")
    assert r.timestamps == "absolute (date)" and t == [1706702400_000_000_000 + k * 100_000 for k in range(6)]


def test_candump_human_t_a_impossible_date_is_unreadable(tmp_path):
    path = tmp_path / "bad.log"
    path.write_text("(2024-01-31 12:00:00.000000)  can0  080   [0] \n(2024-13-45 12:00:00.000100)  can0  080   [0] \n"
                    "(2024-01-31 12:00:00.000200)  can0  181   [2]  00 11\n")
    got, r = ours(path)
    assert got == [{"data": 2}] and (r.unreadable_lines, r.first_unreadable_line) == (1, 2)


def test_candump_human_tz(tmp_path):
    r, t = _human(tmp_path, [f"000.{k:06d}" for k in range(0, 600, 100)], "tz.log")
    assert r.timestamps == "relative" and t == [k * 100_000 for k in range(6)]


def test_candump_human_td(tmp_path):
    r, t = _human(tmp_path, ["000.000000", "000.000300", "000.000100", "000.000200", "000.000100", "000.000100"],
                  "td.log")
    assert r.timestamps == "delta" and t == [0, 300_000, 400_000, 600_000, 700_000, 800_000]


def test_candump_human_without_time_stamps(tmp_path):
    r, t = _human(tmp_path, None, "none.log")
    assert r.timestamps == "none" and t == [0] * 6


# ---------------------------------------------------------------- compressed logs
@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf", ".trc"])
@pytest.mark.parametrize("comp", ["gz", "zst"])
def test_compressed_and_plain_copies_give_the_same_report(tmp_path, suffix, comp):
    import gzip

    import zstandard

    from tools.analysis.analyze import analyze
    from tools.analysis.synthlog import cia402_bus, write_python_can

    plain = write_python_can(tmp_path / f"bus{suffix}", cia402_bus(300))
    raw = plain.read_bytes()
    packed = gzip.compress(raw) if comp == "gz" else zstandard.ZstdCompressor().compress(raw)
    for name in (f"c{suffix}.{comp}", f"magic{suffix}"):   # by its suffix, and by its magic bytes alone
        path = tmp_path / name
        path.write_bytes(packed)
        a, b = analyze(str(plain), 1e6, None, None), analyze(str(path), 1e6, None, None)
        assert a["timing"]["frames"] > 0
        assert {k: v for k, v in a.items() if k != "source"} == {k: v for k, v in b.items() if k != "source"}


def _candump_file(path) -> None:
    from tools.analysis.synthlog import cia402_bus, write_candump

    write_candump(path, [cia402_bus(300)])


def test_truncated_compressed_log_is_read_up_to_the_break(tmp_path):
    import gzip

    path = tmp_path / "t.log"
    _candump_file(path)
    raw = path.read_bytes()
    whole, _ = ours(path)
    cut = tmp_path / "cut.log.gz"
    cut.write_bytes(gzip.compress(raw)[: len(gzip.compress(raw)) // 2])
    got, r = ours(cut, 1 << 14)
    assert 0 < sum(got[0].values()) < sum(whole[0].values())
    assert r.unreadable_lines >= 1 and r.stream_error is not None


def _mutate(line: bytes, rng) -> bytes:
    b = bytearray(line)
    for _ in range(rng.randrange(1, 3)):
        op, i = rng.randrange(4), rng.randrange(max(1, len(b) - 1))
        if op == 0:
            b[i] = rng.choice(b" \t-.0123456789ABCDEFRTxrx;)\x0b\xff")
        elif op == 1:
            del b[i]
        elif op == 2:
            b.insert(i, rng.choice(b" 0F.R"))
        else:
            b[i:i] = b" RTR"
    return bytes(b)


@pytest.mark.parametrize("rate", [0.3, 0.004])   # 0.004: a few odd lines a block, cut apart from it
@pytest.mark.parametrize("version", ["1.0", "1.1", "1.2", "1.3", "2.0", "2.1"])
def test_trc_token_cut_reads_what_the_regex_captures_read(tmp_path, version, rate):
    # the numpy cut of frame lines (tokens) against RE2's captures of the version's regex, the
    # format's definition, on lines mutated at random: the same frames, fields and event data
    import random

    import numpy as np

    from tools.analysis.formats.text import _arrow_lines

    body = {"1.0": "     {n})      {t}  {i}  {l}  {d}\n", "1.1": "     {n})     {t}.{f}  Rx     {i}  {l}  {d}\n",
            "1.2": "     {n})     {t}.{f} {b}  Rx     {i}  {l}  {d}\n",
            "1.3": "     {n})     {t}.{f} {b}  Tx     {i} -  {l}  {d}\n",
            "2.0": "     {n}     {t}.{f} DT {i} Rx {l}  {d}\n",
            "2.1": "     {n}     {t}.{f} DT {b}  {i} Rx -  {l}  {d}\n"}
    head = "" if version == "1.0" else f";$FILEVERSION={version}\n" + TRC_START
    rng = random.Random(version)
    lines = []
    for n in range(1, 3000) if rate > 0.1 else range(10000, 22000):   # (fixed: numbers of one width)
        fixed = rate < 0.1   # PEAK's and python-can's fixed columns: a block's lines a few layouts
        cid = rng.choice([0x000, 0x081, 0x701, 0x181] + ([] if fixed else [0x1ABCDEF0]))
        width = 8 if cid > 0x7FF else 4
        dlc = rng.randrange(1 if fixed else 0, 9)
        f = rng.randrange(1000)
        line = body[version].format(n=n, t=1000 + n, f=f"{f:03d}" if fixed else f, b=rng.randrange(1, 3),
                                    i=f"{cid:0{width}X}", l=dlc, d=" ".join(f"{rng.randrange(256):02X}"
                                                                             for _ in range(dlc)))
        lines.append(_mutate(line.encode(), rng) if rng.random() < rate else line.encode())
    text = head.encode() + b"".join(lines)
    path = tmp_path / "m.trc"
    path.write_bytes(text)
    fast = CanLogReader(path)

    def rows(r, batches):
        return [(int(b.t_ns[i]), int(b.can_id[i]), int(b.dlc[i]), int(b.kind[i]), r.interfaces[b.iface[i]],
                 ev.get(i)) for b in batches for ev in (dict(b.events),) for i in range(len(b))]

    got = rows(fast, list(fast))
    ref = CanLogReader(path)
    ends = np.flatnonzero(np.frombuffer(text, np.uint8) == 10) + 1
    want = rows(ref, [ref._captures(_arrow_lines(text, ends))])
    assert len(want) > 2000 and fast.unreadable_lines > (50 if rate > 0.1 else 0)
    assert got == want
