"""The log's own start time in the report (issue 29): ``log_start`` (ISO-8601 and where it was
read) from the ASC ``date`` header line in any locale, TRC's ``;$STARTTIME`` (days since
1899-12-30) or a 1.x ``Start time:`` comment, the BLF file header's SYSTEMTIME and the MDF4 header;
None for a format that records none (candump). Each expected time is written down by hand."""

from __future__ import annotations

import pytest

from tools.analysis.analyze import analyze

ASC_BODY = "   0.010000 1  181             Rx   d 2 00 11\n   0.020000 1  080             Rx   d 0\n"


def _start(path) -> dict | None:
    return analyze(str(path), 1e6, None, None)["log_start"]


@pytest.mark.parametrize(("date", "iso"), [
    ("Wed Oct 12 10:11:12.123 am 2022", "2022-10-12T10:11:12.123000"),     # python-can's, CANoe's English
    ("Wed Oct 12 10:11:12.123 PM 2022", "2022-10-12T22:11:12.123000"),
    ("Mit Okt 12 10:11:12.123 vorm. 2022", "2022-10-12T10:11:12.123000"),  # German
    ("Do Mär 3 09:00:00 2022", "2022-03-03T09:00:00"),
    ("mer. déc. 14 17:05:00.250 2022", "2022-12-14T17:05:00.250000"),      # French
    ("mar ene 31 08:00:00.000 2023", "2023-01-31T08:00:00"),               # Spanish: "mar" is Tuesday here
    ("Tue Jan 31 12:30:00 am 2023", "2023-01-31T00:30:00"),
])
def test_asc_date_line(tmp_path, date, iso):
    path = tmp_path / "d.asc"
    path.write_text(f"date {date}\nbase hex  timestamps absolute\ninternal events logged\n" + ASC_BODY)
    got = _start(path)
    assert got["time"] == iso and date in got["source"]


def test_asc_without_a_date_line_has_none(tmp_path):
    path = tmp_path / "n.asc"
    path.write_text("base hex  timestamps absolute\n" + ASC_BODY)
    assert _start(path) is None


TRC_21 = (";   Message Number\n;   |         Time Offset (ms)\n"
          "      1         0.000 DT 1      0080 Rx -  0\n      2         0.250 DT 1      0181 Rx -  2    00 11\n")


def test_trc_starttime(tmp_path):
    path = tmp_path / "s.trc"   # 45322.5 days after 1899-12-30: 2024-01-31 noon
    path.write_bytes((";$FILEVERSION=2.1\n;$STARTTIME=45322.5\n;$COLUMNS=N,O,T,B,I,d,R,L,D\n" + TRC_21).encode())
    got = _start(path)
    assert got["time"] == "2024-01-31T12:00:00" and "STARTTIME" in got["source"]


def test_trc_1_x_start_time_comment(tmp_path):
    path = tmp_path / "v11.trc"
    path.write_bytes(b";$FILEVERSION=1.1\n;   Start time: 12.05.2017 15:25:38.562.0\n"
                     b"     1)         0.0  Rx         0080  0\n     2)         1.5  Rx         0181  2  00 11\n")
    got = _start(path)
    assert got["time"] == "2017-05-12T15:25:38.562000" and "Start time" in got["source"]


def _messages(can):
    t0 = 1706702400.123   # 2024-01-31 12:00:00.123 UTC
    return [can.Message(timestamp=t0 + k * 0.001, arbitration_id=0x080 if k % 2 else 0x181, is_extended_id=False,
                        data=b"" if k % 2 else b"\x00\x11", channel=1) for k in range(10)]


def test_blf_header_start_time(tmp_path):
    import can

    path = tmp_path / "s.blf"
    w = can.BLFWriter(str(path))   # the header's start: its first message's time (python-can: UTC)
    for m in _messages(can):
        w.on_message_received(m)
    w.stop()
    got = _start(path)
    assert got["time"] == "2024-01-31T12:00:00.123000" and "BLF" in got["source"]


def test_mf4_header_start_time(tmp_path):
    import datetime

    import can  # before asammdf (see tests/test_log_mf4.py)

    asammdf = pytest.importorskip("asammdf")
    written = tmp_path / "w.mf4"
    w = can.MF4Writer(str(written))
    for m in _messages(can):
        w.on_message_received(m)
    w.stop()
    mdf = asammdf.MDF(str(written))   # the header's start set to a known time
    mdf.header.start_time = datetime.datetime(2024, 1, 31, 12, 0, 0, 123000, tzinfo=datetime.UTC)
    path = tmp_path / "s.mf4"
    mdf.save(str(path), overwrite=True)
    mdf.close()
    got = _start(path)
    assert got["time"] == "2024-01-31T12:00:00.123000+00:00" and "MDF" in got["source"]


def test_candump_records_none(tmp_path):
    path = tmp_path / "c.log"
    path.write_text("(1706702400.123000) can0 080#\n(1706702400.124000) can0 181#0011\n")
    assert _start(path) is None
