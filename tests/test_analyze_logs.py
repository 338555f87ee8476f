"""wmr-hil analyze on CAN logs whose truth is known: generated candump / ASC / BLF logs of a CiA 402
bus (SYNC jitter, TPDO responses, missing and late TPDOs, a bad stretch), several interfaces,
lines that are not frames, --from/--to, --compare and the timeline."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from tools.analysis.analyze import analyze
from tools.analysis.synthlog import Bad, cia402_bus, write_candump, write_python_can

ROOT = Path(__file__).resolve().parent.parent
PERIOD = 2000
BAD = Bad(first=2500, last=3000, sync_jitter_us=400)   # seconds 5–6 of a 2 ms bus: the "bad minute", scaled


def exact(values) -> dict:
    """The order statistics as tools.analysis.timing.stats defines them, computed here with numpy."""
    v = np.sort(np.asarray(values, float))
    n = len(v)
    return {"n": n, "mean": v.mean(), "p50": v[n // 2], "p99": v[min(n - 1, int(n * 0.99))], "min": v[0],
            "max": v[-1]}


def cli(*args):
    return subprocess.run([sys.executable, "-m", "tools.cli", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)


@pytest.fixture(scope="module")
def bus():
    return cia402_bus(4000, period_us=PERIOD, bad=BAD, emcy_at=(2700,))


@pytest.fixture(scope="module")
def logs(bus, tmp_path_factory):
    d = tmp_path_factory.mktemp("logs")
    return {"candump": write_candump(d / "bus.log", [bus]), "asc": write_python_can(d / "bus.asc", bus),
            "blf": write_python_can(d / "bus.blf", bus)}


def close(st: dict, truth: dict, tol: float = 0.125) -> None:
    """Histogram percentiles within half a 250 ns bin of the exact ones; n, min, max, mean exact."""
    assert st["n"] == truth["n"]
    for k in ("p50", "p99"):
        assert abs(st[k] - truth[k]) <= tol, (k, st[k], truth[k])
    for k in ("min", "max", "mean"):
        assert st[k] == pytest.approx(truth[k], abs=2e-3)


@pytest.mark.parametrize("fmt", ["candump", "asc", "blf"])
def test_every_format_gives_the_known_truth(bus, logs, fmt):
    t = analyze(str(logs[fmt]), 1e6, None, None)["timing"]
    assert t["frames"] == len(bus.t_us)
    periods = np.diff(bus.sync_us)
    close(t["sync_period_us"], exact(periods))
    median = exact(periods)["p50"]
    jitter = exact(np.abs(periods - median))
    assert abs(t["sync_jitter_us"]["p99"] - jitter["p99"]) <= 0.25   # half a bin each for value and median
    for node, resp in bus.response_us.items():
        close(t["tpdo_response_us"][str(node)], exact(resp))
    # the wire gives the RPDO → next SYNC time: next SYNC − (SYNC + 900 µs)
    close(t["rpdo_to_next_sync_us"]["1"], exact(periods - 900))
    assert t["missing_tpdos"] == bus.missing and t["late_tpdos"] == bus.late
    assert t["events"]["emcy"] == 1 and t["event_list"][0]["code"] == "0x2310"
    assert t["unreadable_lines"]["count"] == 0 and len(t["interfaces"]) == 1
    assert t["frame_kinds"] == {"data": len(bus.t_us), "fd": 0, "remote": 0, "error": 0, "extended": 0}


def test_two_interfaces_are_kept_apart(tmp_path):
    a = cia402_bus(1500, period_us=2000, iface="can0", seed=4)
    b = cia402_bus(6000, period_us=500, sync_jitter_us=10, response_us=(100, 120), rpdo_after_us=300,
                   iface="can1", seed=5)
    log = write_candump(tmp_path / "any.log", [a, b])
    t = analyze(str(log), 1e6, None, None)["timing"]
    assert set(t["interfaces"]) == {"can0", "can1"} and "sync_period_us" not in t
    assert t["frames"] == len(a.t_us) + len(b.t_us)
    close(t["interfaces"]["can0"]["sync_period_us"], exact(np.diff(a.sync_us)))
    close(t["interfaces"]["can1"]["sync_period_us"], exact(np.diff(b.sync_us)))
    assert t["interfaces"]["can0"]["sync_period_us"]["min"] >= 2000 - 40   # never can1's 500 µs
    one = analyze(str(log), 1e6, None, None, channel="can1")["timing"]
    close(one["sync_period_us"], exact(np.diff(b.sync_us)))
    assert list(one["interfaces"]) == ["can1"] and one["frames"] == len(b.t_us)
    r = cli("analyze", str(log), "--channel", "can7")
    assert r.returncode == 2 and "no interface 'can7'" in r.stderr and "can0, can1" in r.stderr


def test_lines_that_are_not_frames_are_counted_and_kinds_recognised(tmp_path):
    good = cia402_bus(200, seed=6)
    lines = [ln for ln in open(write_candump(tmp_path / "g.log", [good]))]
    extra = {10: "this is not a frame\n", 20: "(1000.1) can0 XYZ#zz\n", 21: "\n",
             30: "(1000.030000) can0 123##1112233445566778899AABB R\n",   # CAN FD, 12 bytes, BRS
             31: "(1000.030001) can0 181#R\n", 32: "(1000.030002) can0 205#R4\n",   # remote
             40: "(1000.040000) can0 20000080#0000000000000000\n",      # error frame
             41: "(1000.040001) can0 0CF00400#0102030405060708\n",      # extended id (J1939)
             50: "(1000.05) can0 080#0\n"}                               # odd data digits
    for at in sorted(extra, reverse=True):
        lines.insert(at, extra[at])
    text = "".join(lines) + "(1000.999999) can0 18"                     # cut off mid-line, no newline
    log = tmp_path / "mixed.log"
    log.write_text(text)
    t = analyze(str(log), 1e6, None, None)["timing"]
    assert t["unreadable_lines"] == {"count": 4, "first_line": 11}      # 1-based; blank line not counted
    k = t["frame_kinds"]
    assert (k["fd"], k["remote"], k["error"], k["extended"]) == (1, 2, 1, 1)
    assert k["data"] == len(good.t_us)
    assert t["frames"] == len(good.t_us) + 5
    assert t["unknown_ids"] == {"0x123": 1, "0xCF00400": 1}
    close(t["sync_period_us"], exact(np.diff(good.sync_us)))             # garbage never shifts the series
    r = cli("analyze", str(log))
    assert r.returncode == 0 and "unreadable lines: 4 (first: line 11)" in r.stdout and "Traceback" not in r.stderr


def test_from_to_restrict_the_analysis(logs, bus):
    t = analyze(str(logs["candump"]), 1e6, None, None, t_from=2.0, t_to=4.0)["timing"]
    t0 = bus.t_us[0]
    inside = bus.sync_us[(bus.sync_us >= t0 + 2_000_000) & (bus.sync_us < t0 + 4_000_000)]
    close(t["sync_period_us"], exact(np.diff(inside)))
    assert t["frames"] == int(((bus.t_us >= t0 + 2_000_000) & (bus.t_us < t0 + 4_000_000)).sum())


def test_timeline_and_compare_show_the_bad_stretch(logs, bus, tmp_path):
    good = write_candump(tmp_path / "good.log", [cia402_bus(4000, period_us=PERIOD)])
    out = tmp_path / "plots"
    r = cli("analyze", str(logs["candump"]), "--plots", str(out), "--json", str(tmp_path / "a.json"))
    assert r.returncode == 0, r.stderr
    assert (out / "timeline.png").stat().st_size > 10_000
    tl = pq.read_table(out / "timeline.parquet").to_pylist()
    assert [row["t_s"] for row in tl] == [float(i) for i in range(8)]   # 8 s of bus, 1 s windows
    bad_s = {int((bus.sync_us[BAD.first] - bus.t_us[0]) // 1_000_000)}   # the window the stretch falls in
    bad_s.add(int((bus.sync_us[BAD.last - 1] - bus.t_us[0]) // 1_000_000))
    worst = max(tl, key=lambda row: row["sync_jitter_p99_us"])
    assert int(worst["t_s"]) in bad_s
    assert sum(row["missing_tpdos"] for row in tl) == bus.missing
    assert sum(row["late_tpdos"] for row in tl) == bus.late
    assert {int(row["t_s"]) for row in tl if row["late_tpdos"] or row["missing_tpdos"]} == bad_s
    assert sum(row["emcy"] for row in tl) == 1
    assert all(row["frames"] > 0 and 0 < row["bus_load"] < 1 for row in tl)
    doc = json.loads((tmp_path / "a.json").read_text())
    assert int(doc["timeline"]["worst"][0]["t_s"]) in bad_s
    r = cli("analyze", "--compare", str(good), str(logs["candump"]), "--json", str(tmp_path / "c.json"))
    assert r.returncode == 0, r.stderr
    assert "sync_jitter_us.p99" in r.stdout and "B - A" in r.stdout
    rows = {row["figure"]: row for row in json.loads((tmp_path / "c.json").read_text())["rows"]}
    assert rows["missing_tpdos"] == {"figure": "missing_tpdos", "a": 0, "b": bus.missing, "diff": bus.missing}
    assert rows["sync_jitter_us.max"]["diff"] > 100                      # 400 µs of jitter against 40
    assert rows["frames"]["diff"] == len(bus.t_us) - rows["frames"]["a"]


def _mixed_messages(n: int = 2000, seed: int = 1) -> list:
    """Random classic, extended-id, remote, CAN FD and error frames on two channels."""
    import random

    import can

    rng = random.Random(seed)
    out, t = [], 1000.0

    def payload(k):
        return bytes(rng.randrange(256) for _ in range(k))
    for _ in range(n):
        t += rng.uniform(1e-4, 2e-3)
        kind, ch = rng.random(), rng.choice([0, 1])
        if kind < 0.7:
            m = can.Message(timestamp=t, arbitration_id=rng.choice([0x80, 0x181, 0x182, 0x201, 0x702, 0x0]),
                            is_extended_id=False, data=payload(rng.randrange(9)), channel=ch)
        elif kind < 0.8:
            m = can.Message(timestamp=t, arbitration_id=rng.randrange(1 << 29), is_extended_id=True,
                            data=payload(rng.randrange(9)), channel=ch)
        elif kind < 0.88:
            m = can.Message(timestamp=t, arbitration_id=rng.randrange(0x800), is_extended_id=False,
                            is_remote_frame=True, dlc=rng.randrange(9), channel=ch)
        elif kind < 0.95:
            m = can.Message(timestamp=t, arbitration_id=rng.randrange(0x800), is_extended_id=False, is_fd=True,
                            bitrate_switch=True, data=payload(rng.choice([12, 16, 24, 32, 48, 64])), channel=ch)
        else:
            m = can.Message(timestamp=t, is_error_frame=True, arbitration_id=0, channel=ch)
        out.append(m)
    return out


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_frames_agree_with_python_cans_reader(tmp_path, suffix):
    # python-can writes the log and reads it back; the vectorised reader (small blocks, so that
    # blocks, layouts and the RE2 path for FD lines all take part) gives the same frames
    import can

    from tools.analysis.formats import CanLogReader
    from tools.analysis.formats.frames import ERR, EXT, FD, RTR

    path = tmp_path / f"mixed{suffix}"
    writer = {".asc": can.ASCWriter, ".blf": can.BLFWriter, ".log": can.CanutilsLogWriter}[suffix](str(path))
    for m in _mixed_messages():
        writer.on_message_received(m)
    writer.stop()
    ref = list(can.LogReader(str(path)))
    reader = CanLogReader(path, block_bytes=1 << 14)
    got = [(int(b.t_ns[i]), int(b.can_id[i]), int(b.dlc[i]), int(b.kind[i]), reader.interfaces[b.iface[i]])
           for b in reader for i in range(len(b))]
    assert reader.unreadable_lines == 0 and len(got) == len(ref) == 2000
    t0_ref, t0_got = round(ref[0].timestamp * 1e9), got[0][0]
    for m, (t_ns, cid, dlc, kind, _iface) in zip(ref, got):
        assert abs((t_ns - t0_got) - (round(m.timestamp * 1e9) - t0_ref)) <= 1000   # µs text, 10 µs BLF units
        if m.is_error_frame:
            assert kind & ERR
            continue
        assert kind == EXT * m.is_extended_id | RTR * m.is_remote_frame | FD * m.is_fd
        assert (cid, dlc) == (m.arbitration_id, m.dlc)
    pairs = {(m.channel, g[4]) for m, g in zip(ref, got) if not m.is_error_frame}   # one name per channel
    assert len(pairs) == len({c for c, _ in pairs}) == len({n for _, n in pairs}) == 2


def _kind_key(m) -> int:
    return 3 if m.is_error_frame else 2 if m.is_fd else 1 if m.is_extended_id or m.is_remote_frame else 0


@pytest.mark.parametrize("grouped", [False, True])
@pytest.mark.parametrize("block_bytes", [1 << 10, 1 << 14, 8 << 20])
def test_blf_frames_and_event_data_agree_at_every_block_size(tmp_path, block_bytes, grouped):
    # small containers (objects split across them) read in blocks of one to a few hundred objects
    # and in the default block; ``grouped``: the objects of every 200 sorted by kind, so that
    # blocks are runs of one object type (strided numpy views, FD / error runs one by one);
    # else the mixed traffic has more runs than MAX_RUNS in a block (the signature search).
    # The same frames and the data of NMT / heartbeat rows as python-can's reader
    import can

    from tools.analysis.formats import CanLogReader

    msgs = _mixed_messages(seed=7)
    if grouped:
        msgs = [m for i in range(0, len(msgs), 200) for m in sorted(msgs[i:i + 200], key=_kind_key)]
    path = tmp_path / "mixed.blf"
    writer = can.BLFWriter(str(path), max_container_size=3000)
    for m in msgs:
        writer.on_message_received(m)
    writer.stop()
    ref = list(can.LogReader(str(path)))
    reader = CanLogReader(path, block_bytes=block_bytes)
    got, data = [], {}
    for b in reader:
        data.update({len(got) + r: d for r, d in b.events})
        got += [(int(b.can_id[i]), int(b.dlc[i])) for i in range(len(b))]
    assert reader.unreadable_lines == 0 and reader.lines == len(ref) == 2000
    assert got == [(0 if m.is_error_frame else m.arbitration_id, 0 if m.is_error_frame else m.dlc) for m in ref]
    plain = [i for i, m in enumerate(ref) if not (m.is_error_frame or m.is_extended_id or m.is_remote_frame
                                                   or m.is_fd) and m.arbitration_id in (0x0, 0x702)]
    assert plain and sorted(data) == plain
    assert all(data[i] == bytes(ref[i].data) for i in plain)


@pytest.mark.parametrize("keys", [[], [5], [1, 1, 2, 3, 3, 3, 9], [3, 1, 3, 2, 1, 9, 2], [4, 4, 4]])
def test_first_and_last_of_each_key(keys):
    from tools.analysis.wire import _first_of_each, _last_of_each

    k = np.asarray(keys, np.int64)
    first, last = {}, {}
    for i, v in enumerate(keys):
        first.setdefault(v, i)
        last[v] = i
    assert _first_of_each(k).tolist() == [first[v] for v in sorted(first)]
    assert _last_of_each(k).tolist() == [last[v] for v in sorted(last)]
