"""tools.analysis.formats.candump's and .asc's numpy-checked paths (no regex, no pyarrow) against RE2's
captures of CANDUMP_RE / ASC_RE, the formats' definition: on lines mutated at random both take
the same lines as frames, with the same fields and event data, and count the same lines
unreadable, with the same first one."""

import random

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pytest

from tools.analysis.formats import CanLogReader
from tools.analysis.formats.candump import CANDUMP_RE
from tools.analysis.formats.text import _arrow_lines
from tools.analysis.synthlog import candump_lines, cia402_bus, write_python_can

ALPHABET = b"0123456789abcdefABCDEFgG #().R\r\t\x80\xff\x7f!_-"


def _mutate(b: bytearray, rng: random.Random) -> bytes:
    """Three lines in ten get one byte replaced, deleted or inserted anywhere (the newline kept)."""
    r = rng.random()
    if r < 0.3 and len(b) > 1:
        i = rng.randrange(len(b) - 1)
        c = ALPHABET[rng.randrange(len(ALPHABET))]
        if r < 0.1:
            b[i] = c
        elif r < 0.2:
            del b[i]
        else:
            b.insert(i, c)
    return bytes(b)


def mutated(seed: int, n: int = 3000) -> bytes:
    rng = random.Random(seed)
    base = candump_lines([cia402_bus(n // 5, seed=seed, emcy_at=(3, 7))])
    if seed % 2:   # python-can's CanutilsLogWriter: a direction after the data, " R" or " T"
        base = [line[:-1] + (" R\n" if i % 3 else " T\n") for i, line in enumerate(base)]
    base += ["(1700000000.123456) vcan0 1ABCDEF0#DEADBEEF\n", "(1700000000.123456) can0 123##1001122\n",
             "(1700000000.123456) can0 123#R\n", "(1700000000.1234) can0 7FF#R3\n", "(1.5) c 1#\n",
             "(1700000000.12345678) can0 080#00 T\n", "(1.000001) can0 701#05\r\n", "(2.5) can0 181#0011  \n",
             "(2.5) can0 181#0011\t\n", "(2.5) can0 181#0011 R\n", "(2.5) can0 181##1\n", "(2.5) can0 181##10011 \n",
             "(2.5)\tcan0 181#00\n", "(2.5) can0\t181#00\n", " (2.5) can0 181#00\n", "(2.5) can0 181#R0011\n"] * 3
    out = [_mutate(bytearray(line.encode()), rng) for line in base]
    rng.shuffle(out)
    return b"".join(out)


def frames(reader: CanLogReader, batches) -> list[tuple]:
    rows = []
    for b in batches:
        ev = dict(b.events)
        rows += [(int(t), int(i), int(d), int(k), reader.interfaces[int(f)], ev.get(r))
                 for r, (t, i, d, k, f) in enumerate(zip(b.t_ns, b.can_id, b.dlc, b.kind, b.iface))]
    return rows


@pytest.mark.parametrize("seed", range(6))
def test_the_checked_path_takes_what_the_regex_takes(tmp_path, seed):
    text = mutated(seed)
    path = tmp_path / "m.log"
    path.write_bytes(text)
    fast = CanLogReader(path)
    got = frames(fast, list(fast))
    ref = CanLogReader(path)   # every line through RE2: a match, its captures
    ends = np.flatnonzero(np.frombuffer(text, np.uint8) == 10) + 1
    lines = _arrow_lines(text, ends)
    ok = pc.match_substring_regex(lines, CANDUMP_RE).to_numpy(zero_copy_only=False)
    blank = pc.match_substring_regex(lines, r"^\s*$").to_numpy(zero_copy_only=False)
    want = frames(ref, [ref._candump_captures(lines.filter(pa.array(ok)))])
    bad = np.flatnonzero(~ok & ~blank)
    assert len(want) > 2000 and len(bad) > 100   # both kinds of line are there
    assert got == want
    assert (fast.unreadable_lines, fast.first_unreadable_line) == (len(bad), int(bad[0]) + 1)
    assert fast.lines == len(ends)


@pytest.mark.parametrize("writer", ["synthlog", "python-can"])
def test_a_clean_log_needs_no_pyarrow(tmp_path, writer):
    import subprocess
    import sys

    path = tmp_path / "c.log"
    if writer == "python-can":   # its lines end in a direction: "(1000.000019) can1 080#00 R"
        write_python_can(path, cia402_bus(200))
        assert path.read_text().splitlines()[0].endswith(" R")
    else:
        path.write_text("".join(candump_lines([cia402_bus(200)])))
    code = ("import sys; from tools.analysis.formats import CanLogReader; r = CanLogReader(sys.argv[1]); "
            "n = sum(len(b) for b in r); print(n, r.unreadable_lines, 'pyarrow' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["1000", "0", "False"]


def test_a_block_of_only_odd_layouts_is_read_by_the_captures(tmp_path):
    # every frame line in a layout the positions cannot cut (blanks other than one space): the
    # captures alone (an empty fast batch raised ValueError on the empty name columns)
    path = tmp_path / "tabs.log"
    path.write_bytes(b"(1.000000)\tcan0 181#00\n(1.000100) can0\t701#05\n(1.000200)  can1 080#\n")
    r = CanLogReader(path)
    got = frames(r, list(r))
    assert got == [(1_000_000_000, 0x181, 1, 0, "can0", None), (1_000_100_000, 0x701, 1, 0, "can0", b"\x05"),
                   (1_000_200_000, 0x080, 0, 0, "can1", None)]
    assert (r.lines, r.unreadable_lines) == (3, 0)


ASC_ODD = [b"   0.001000 1  1ABCDEF0x       Rx   d 8 00 11 22 33 44 55 66 77\n",
           b"   0.001000 1  7FF             Tx   r 4\n",
           b"   0.001000 CANFD   1 Rx 181 1 0 8 8 00 00 00 00 00 00 00 00\n",
           b"   0.001000 1  ErrorFrame\n", b"   0.001000 1 181 Rx d 8 00 00 00 00 00 00 00 00\n",
           b"\t0.001000\t1\t181\tRx\td\t2\t00\t00\n", b"   0.001000 1  181x            Rx   d 2 00 00\n",
           b"   0.001000 1  081             Rx   d 8 10 23 01 00 00 00 00 00\n", b"// a comment\n",
           b"   0.001000 12 181             Rx   d 8 00 00 00 00 00 00 00 00\n", b"\n",
           b"   0.001000 1  123456789       Rx   d 1 00\n", b"   0.001000 1  181 x           Rx   d 1 00\n"]


def asc_mutated(seed: int, path) -> bytes:
    write_python_can(path, cia402_bus(600, seed=seed, emcy_at=(3, 7)))
    lines = path.read_bytes().splitlines(keepends=True)
    head, body = lines[:5], lines[5:] + ASC_ODD * 3
    rng = random.Random(seed)
    out = [_mutate(bytearray(line), rng) for line in body]
    rng.shuffle(out)
    return b"".join(head + out)


@pytest.mark.parametrize("seed", range(6))
def test_the_checked_asc_path_reads_what_the_regex_path_reads(tmp_path, seed):
    text = asc_mutated(seed, tmp_path / "src.asc")
    path = tmp_path / "m.asc"
    path.write_bytes(text)
    fast = CanLogReader(path)
    got = frames(fast, list(fast))
    ref = CanLogReader(path)   # every line through RE2: a match, its captures
    ends = np.flatnonzero(np.frombuffer(text, np.uint8) == 10) + 1
    res = ref._asc(_arrow_lines(text, ends), np.arange(1, len(ends) + 1))
    want = frames(ref, [res[0]])
    assert len(want) > 2000 and ref.unreadable_lines > 100   # both kinds of line are there
    assert got == want
    assert (fast.unreadable_lines, fast.first_unreadable_line) == (ref.unreadable_lines, ref.first_unreadable_line)


def test_the_analysis_does_not_depend_on_where_a_block_ends(tmp_path):
    """The report and every timeline row the same whether the frames come in one block or in two
    cut anywhere: what a block leaves open (the last SYNC's window, whose TPDOs count in it and
    may come in the next block) is carried, never closed early. SYNCs at exact 2 ms steps, windows
    of 250.1 ms: the SYNC at 250.0 ms is in window 0, its TPDOs (150 and 300 µs later) in window 1."""
    from tools.analysis.formats.frames import FrameBatch
    from tools.analysis.wire import WireAnalysis

    bus = cia402_bus(400, sync_jitter_us=0, response_jitter_us=0)
    path = tmp_path / "b.log"
    path.write_text("".join(candump_lines([bus])))
    (whole,) = list(CanLogReader(path))

    def analysed(parts: list[FrameBatch]):
        wa = WireAnalysis(0.2501)
        for part in parts:
            wa.add(part)
        return [(acc.report(1e6), acc.timeline_rows(1e6)) for acc in wa.finish().values()]

    ref = analysed([whole])
    assert len(ref[0][1]) == 4 and ref[0][1][1]["tpdo_response_p50_us"] is not None
    rows = np.arange(len(whole))
    edge = int(np.searchsorted(whole.t_ns, whole.t_ns[0] + 250_100_000))
    for cut in range(edge - 6, edge + 6):
        assert analysed([whole.take(rows < cut), whole.take(rows >= cut)]) == ref, cut


@pytest.mark.parametrize("fmt", [".log", ".asc", ".blf"])
def test_the_analysis_does_not_depend_on_where_blocks_end(tmp_path, fmt, monkeypatch):
    """The report and every timeline row the same whether the log is read in blocks of 8 MB (one
    block here) or of a few hundred lines: what a block leaves open (the last SYNC's window, whose
    TPDOs may come in the next block) is carried, never closed early."""
    import tools.analysis.analyze as ac
    from tools.analysis.formats import reader_for
    from tools.analysis.synthlog import Bad, write_candump

    bus = cia402_bus(3000, bad=Bad(1000, 1400, sync_jitter_us=500), emcy_at=(5, 1200))
    path = tmp_path / f"bus{fmt}"
    write_candump(path, [bus]) if fmt == ".log" else write_python_can(path, bus)

    def run(block_bytes):
        monkeypatch.setattr(ac, "CanLogReader", lambda p: reader_for(p)(p, block_bytes))
        return [ac._log_timing(path, 1e6, None, w, None, None) for w in (1.0, 0.25)]

    whole = run(8 << 20)
    assert sum(len(rows) for _, r, _ in whole for rows in r.values()) >= 30   # 6 s: 6 + 24 windows
    for block_bytes in (1 << 12, 3 << 12):
        assert run(block_bytes) == whole
