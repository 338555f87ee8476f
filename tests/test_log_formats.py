"""tools.analysis.formats' registry: which reader serves a CAN log. A file's first bytes name its
format (BLF's ``LOGG``, an ASC ``date``/``base`` header, a candump frame line) whatever its suffix;
without them the suffix does; a file that has neither is refused, by name, with the formats known."""

import shutil

import numpy as np
import pytest

from tools.analysis.formats import CanLogReader, LogReadError, reader_for
from tools.analysis.formats.asc import AscReader
from tools.analysis.formats.blf import BlfReader
from tools.analysis.formats.candump import CandumpReader
from tools.analysis.synthlog import cia402_bus, write_candump, write_python_can

READER = {".log": CandumpReader, ".asc": AscReader, ".blf": BlfReader}


def _frames(path):
    r = CanLogReader(path)
    cols = [np.concatenate([getattr(b, k) for b in r]) for k in ("t_ns", "can_id", "dlc", "kind", "iface")]
    return r.format, r.lines, r.unreadable_lines, r.interfaces, [c.tolist() for c in cols]


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
@pytest.mark.parametrize("name", ["no_suffix", "wrong.txt", "other_format"])
def test_a_log_is_known_by_its_first_bytes_whatever_its_suffix(tmp_path, suffix, name):
    bus = cia402_bus(300)
    right = tmp_path / f"bus{suffix}"
    write_candump(right, [bus]) if suffix == ".log" else write_python_can(right, bus)
    if name == "other_format":   # a suffix of another format: the content wins
        name = "bus" + {".log": ".asc", ".asc": ".blf", ".blf": ".log"}[suffix]
    moved = tmp_path / name
    shutil.copy(right, moved)
    assert reader_for(right) is reader_for(moved) is READER[suffix]
    got = _frames(moved)
    assert got == _frames(right) and got[0] == READER[suffix].format and len(got[4][0]) == 1500


def test_without_telling_first_bytes_the_suffix_decides(tmp_path):
    # a candump log whose first line is garbage, an ASC log without its header: their suffix says
    bus = cia402_bus(50)
    log = tmp_path / "g.log"
    write_candump(log, [bus])
    log.write_bytes(b"garbage\n" + log.read_bytes())
    asc = tmp_path / "h.asc"
    write_python_can(asc, bus)
    asc.write_bytes(b"".join(asc.read_bytes().splitlines(keepends=True)[3:]))
    assert (reader_for(log), reader_for(asc)) == (CandumpReader, AscReader)
    r = CanLogReader(log)
    assert sum(len(b) for b in r) == 250 and (r.unreadable_lines, r.first_unreadable_line) == (1, 1)
    assert sum(len(b) for b in CanLogReader(asc)) == 250


@pytest.mark.parametrize("name, content", [("x.bin", bytes(range(256)) * 4), ("noname", b""),
                                           ("notes.txt", b"(1.5) not a frame\nhello\n")])
def test_an_unknown_file_is_refused_by_name_with_the_formats_known(tmp_path, name, content):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(LogReadError) as exc:
        CanLogReader(path)
    msg = str(exc.value)
    assert str(path) in msg and "\n" not in msg
    for reader in (CandumpReader, AscReader, BlfReader):
        assert reader.title in msg and reader.suffixes[0] in msg


def test_a_missing_file_is_refused_by_name(tmp_path):
    with pytest.raises(LogReadError, match="no such file") as exc:
        CanLogReader(tmp_path / "gone.log")
    assert str(tmp_path / "gone.log") in str(exc.value)
