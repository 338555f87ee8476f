"""PEAK TRC logs (PCAN-View, PCAN-Explorer; python-can's ``TRCWriter``), file versions 1.0, 1.1,
1.2, 1.3, 2.0 and 2.1: a ``;`` header, then one event a line, read as :class:`FrameBatch` blocks.

Line kinds, by the header's ``;$FILEVERSION=`` (none: 1.0, as python-can reads it):

- 1.0 ``N) time id dlc data…`` (``FFFFFFFF``: bus information, not a frame);
- 1.1 ``N) time Rx|Tx id dlc data…``, 1.2 adds the bus before the type (``N) time bus Rx id …``),
  1.3 a reserved column after the id (``N) time bus Rx id - dlc …``); ``RTR`` after the dlc: a
  remote frame; type ``Error``: an error frame; ``Warng`` (bus warnings): not a frame;
- 2.0 / 2.1: the columns the header's ``;$COLUMNS=`` names (``N,O,T,B,I,d,R,L,D`` in 2.1, no bus
  in 2.0: ``N,O,T,I,d,l,D``), types ``DT`` (data), ``RR`` (remote), ``FD``, ``FB`` (FD, bit rate
  switch), ``FE`` (FD, error state), ``BI`` (both), ``ER`` (an error frame); ``ST`` (status),
  ``EC`` (error counters), ``EV`` (events): not frames.

An id of more than 4 hex digits is extended (python-can's rule). ``;`` lines and blank lines are
structure; any other line is unreadable (counted, the first one numbered). Units: ``t_ns`` the
time offset as written (ms, up to 6 decimals read exactly), relative to the file's start, which
``start_ns`` gives (``;$STARTTIME=``, days since 1899-12-30, as epoch ns; None if absent); the
data length in bytes (an FD ``L`` column is a DLC, turned into bytes); buses named ``bus1``,
``bus2``… (a version without a bus column: ``bus1``, python-can's channel 1).

Differences from python-can's ``TRCReader`` (the reference): it reads 1.2 files as 1.0 (wrong
columns) and skips ``ER`` and ``Error`` lines; here they are read as written (1.2's bus column,
error frames counted as error frames).

Every line goes through RE2 (pyarrow's compute kernels), one regex a file version (for 2.x built
from its columns): a match, its captures.
"""

from __future__ import annotations

import re
from datetime import UTC, datetime, timedelta

import numpy as np

from tools.analysis.formats.frames import ERR, EXT, FD, RTR, FrameBatch
from tools.analysis.formats.text import TextLogReader, _arrow, _arrow_lines, _events, _hex

_EPOCH_1899 = datetime(1899, 12, 30, tzinfo=UTC)
_DLC_LEN = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64], np.int16)
_DATA = rb"(?P<data>(?:\s+[0-9A-Fa-f]{2})*)"
_TIME = rb"(?P<ms>\d+)(?:\.(?P<frac>\d+))?"
_N1 = rb"^\s*\d+\)\s+" + _TIME + rb"\s+"
_ID = rb"(?P<id>[0-9A-Fa-f]{1,8})"
_TAIL1 = rb"\s+(?P<dlc>\d+)(?:\s+(?P<rtr>RTR)\b)?" + _DATA
V1_RE = {
    "1.0": _N1 + rb"(?P<t>)" + _ID + _TAIL1,
    "1.1": _N1 + rb"(?P<t>Rx|Tx|Error)\s+" + _ID + _TAIL1,
    "1.2": _N1 + rb"(?P<bus>\d+)\s+(?P<t>Rx|Tx|Error)\s+" + _ID + _TAIL1,
    "1.3": _N1 + rb"(?P<bus>\d+)\s+(?P<t>Rx|Tx|Error)\s+" + _ID + rb"\s+\S+" + _TAIL1,
}
# not frames, not unreadable: comments, blank lines, bus warnings / information, status lines
V1_STRUCTURE = rb"^\s*(;|$)|^\s*\d+\)\s+\S+\s+(?:\d+\s+)?(?:Warng\s|FFFFFFFF\s)"
V2_FRAME_TYPES = rb"DT|RR|FD|FB|FE|BI|ER"
V2_STRUCTURE = rb"^\s*(;|$)|^\s*\d+\s+\S+\s+(?:ST|EC|EV)\b"
_V2_COLUMN = {"N": rb"\d+", "O": _TIME, "T": rb"(?P<t>" + V2_FRAME_TYPES + rb")", "B": rb"(?P<bus>\d+)",
              "I": rb"(?P<id>[0-9A-Fa-f]{1,8}|-)", "d": rb"(?:Rx|Tx|-)", "R": rb"\S+", "L": rb"(?P<dlc>\d+)",
              "l": rb"(?P<len>\d+)"}
_DEFAULT_COLUMNS = {"2.0": "N,O,T,I,d,l,D", "2.1": "N,O,T,B,I,d,R,L,D"}


def v2_regex(columns: str) -> bytes | None:
    """The frame regex of a 2.x file whose ``;$COLUMNS=`` is ``columns`` (None: columns not known
    here, or no time, type, id or length column)."""
    cols = [c.strip() for c in columns.split(",") if c.strip()]
    if not {"O", "T", "I"} <= set(cols) or not {"L", "l"} & set(cols):
        return None
    parts = []
    for i, c in enumerate(cols):
        if c == "D":
            if i != len(cols) - 1:
                return None
            return rb"^\s*" + rb"\s+".join(parts) + _DATA
        if c not in _V2_COLUMN:
            return None
        parts.append(_V2_COLUMN[c])
    return rb"^\s*" + rb"\s+".join(parts) + _DATA


def _start_ns(value: bytes) -> int | None:
    try:
        days = float(value.strip())
    except ValueError:
        return None
    return round((_EPOCH_1899 + timedelta(days=days)).timestamp() * 1e9)


class TrcReader(TextLogReader):
    """The frames of a PEAK TRC log (see the module); buses named ``bus1``, ``bus2``…; after
    reading, ``version`` (the file version read) and ``start_ns`` (the file's start, epoch ns)."""

    format = "trc"
    title = "PEAK TRC"
    suffixes = (".trc",)
    iface_prefix = "bus"

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.version = "1.0"
        self.columns: str | None = None
        self.start_ns: int | None = None
        self._regex: bytes | None = None
        self._directives(self._head())

    @staticmethod
    def sniff(head: bytes) -> bool:
        """A ``;$FILEVERSION=`` line among the first lines."""
        return re.search(rb"(?m)^\s*;\$FILEVERSION=", head) is not None

    def _head(self) -> bytes:
        with self._open() as fh:
            return fh.read(1 << 16)

    def _directives(self, text: bytes) -> None:
        """The header's ``;$FILEVERSION``, ``;$STARTTIME``, ``;$COLUMNS`` (up to the first frame)."""
        for m in re.finditer(rb"(?m)^\s*;\$(FILEVERSION|STARTTIME|COLUMNS)=([^\r\n]*)", text):
            key, value = m.group(1), m.group(2).strip()
            if key == b"FILEVERSION":
                self.version = value.decode("ascii", "replace")
            elif key == b"STARTTIME":
                self.start_ns = _start_ns(value)
            else:
                self.columns = value.decode("ascii", "replace")
        if self.version.startswith("2"):
            self._regex = v2_regex(self.columns or _DEFAULT_COLUMNS.get(self.version, _DEFAULT_COLUMNS["2.1"]))
        else:
            self._regex = V1_RE.get(self.version, V1_RE["1.0"] if self.version in ("", "1.0") else None)

    def _block(self, buf: bytes, ends: np.ndarray, first_line: int) -> FrameBatch | None:
        pa, pc = _arrow()
        lines = _arrow_lines(buf, ends)
        numbers = np.arange(first_line, first_line + len(ends))
        structure = V2_STRUCTURE if self.version.startswith("2") else V1_STRUCTURE
        if self._regex is None:   # a version or columns not known here: every non-structure line unreadable
            bad = ~pc.match_substring_regex(lines, structure).to_numpy(zero_copy_only=False)
            self._count_bad(bad, numbers)
            return None
        m = pc.extract_regex(lines, self._regex)
        ok = m.is_valid().to_numpy(zero_copy_only=False)
        rest = np.flatnonzero(~ok)
        if rest.size:
            bad = np.zeros(len(ends), bool)
            bad[rest] = ~pc.match_substring_regex(lines.take(pa.array(rest)), structure).to_numpy(zero_copy_only=False)
            self._count_bad(bad, numbers)
        if not ok.any():
            return None
        if not ok.all():
            m = m.filter(pa.array(ok))
        ids = m.field("id")
        if not self.version.startswith("2"):   # 1.x: id FFFFFFFF is bus information, not a frame
            info = pc.equal(pc.utf8_upper(ids.cast(pa.string())), pa.scalar("FFFFFFFF")).to_numpy(zero_copy_only=False)
            if info.any():
                m = m.filter(pa.array(~info))
                if len(m) == 0:
                    return None
                return self._frames(m)
        return self._frames(m)

    def _frames(self, m) -> FrameBatch:
        pa, pc = _arrow()
        names = [m.type.field(i).name for i in range(m.type.num_fields)]
        k = len(m)
        typ = m.field("t").to_numpy(zero_copy_only=False).astype("S2")
        ms = pc.cast(m.field("ms").cast(pa.string()), pa.int64()).to_numpy()
        frac = pc.utf8_slice_codeunits(pc.utf8_rpad(pc.fill_null(m.field("frac"), b"").cast(pa.string()), 6, "0"), 0, 6)
        t_ns = ms * 1_000_000 + pc.cast(frac, pa.int64()).to_numpy()
        ids = m.field("id")
        is_err = (typ == b"ER") | (typ == b"Er")   # "Error" cut to two bytes
        id_text = pc.if_else(pc.equal(ids, pa.scalar(b"-")), pa.scalar(b"0"), ids)
        ext = (pc.binary_length(id_text).to_numpy() > 4) & ~is_err
        raw_id = np.where(is_err, 0, _hex(id_text))
        if "len" in names:
            dlc = pc.cast(m.field("len").cast(pa.string()), pa.int64()).to_numpy()
        else:
            dlc = pc.cast(m.field("dlc").cast(pa.string()), pa.int64()).to_numpy()
        fd = np.isin(typ, (b"FD", b"FB", b"FE", b"BI"))
        if fd.any() and "len" not in names:
            dlc = np.where(fd, _DLC_LEN[np.clip(dlc, 0, 15)], dlc)
        rtr = typ == b"RR"
        if "rtr" in names:
            rtr |= pc.is_valid(m.field("rtr")).to_numpy(zero_copy_only=False) & (
                pc.binary_length(pc.fill_null(m.field("rtr"), b"")).to_numpy() > 0)
        dlc = np.where(is_err, 0, np.clip(dlc, 0, 64)).astype(np.int16)
        kind = np.where(is_err, ERR, ext * EXT | rtr * RTR | fd * FD).astype(np.uint8)
        can_id = (raw_id & np.where(ext, 0x1FFFFFFF, 0x7FF)).astype(np.uint32)
        bus = m.field("bus") if "bus" in names else pa.array([b"1"] * k, pa.binary())
        bus = pc.if_else(pc.equal(pc.binary_length(bus), 0), pa.scalar(b"1"), bus)
        data = pc.replace_substring(m.field("data"), b" ", b"")
        data = pc.replace_substring(pc.replace_substring(data, b"\t", b""), b"\r", b"")
        return FrameBatch(t_ns, can_id, dlc, kind, self._iface_ids(bus), _events(can_id, kind, data))
