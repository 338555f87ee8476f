"""ASAM MDF4 bus logs (issue 29, the optional ``[mf4]`` extra): written by python-can's ``MF4Writer``
(built on asammdf) with frames of every kind on two buses, read back by ``wmr-hil analyze`` with
the counts per kind and interface the written messages have; without asammdf a ``.mf4`` is one
line naming the extra."""

from __future__ import annotations

import json
import random
import sys

import pytest

from tools.cli import main

MDF_HEAD = b"MDF     4.10    " + bytes(48)   # an MDF4 file's identification block: enough to be sniffed


def _messages(seed: int):
    import can

    rng = random.Random(seed)
    out, t = [], 1_700_000_000.0
    for _ in range(400):
        t += rng.randrange(1, 3000) * 1e-6
        kind = rng.choice(["data", "data", "fd", "remote", "error"])
        ext = rng.random() < 0.3
        cid = rng.randrange(1 << 29 if ext else 0x800)
        ch = rng.choice([1, 2])
        if kind == "error":
            out.append(can.Message(timestamp=t, is_error_frame=True, channel=ch))
        elif kind == "fd":
            out.append(can.Message(timestamp=t, arbitration_id=cid, is_extended_id=ext, is_fd=True, channel=ch,
                                   data=bytes(rng.choice([1, 8, 12, 64]))))
        elif kind == "remote":
            out.append(can.Message(timestamp=t, arbitration_id=cid, is_extended_id=ext, is_remote_frame=True,
                                   dlc=rng.randrange(9), channel=ch))
        else:
            out.append(can.Message(timestamp=t, arbitration_id=cid, is_extended_id=ext, channel=ch,
                                   data=bytes(rng.randrange(9))))
    return out


def _expected(messages) -> dict[str, dict[str, int]]:
    """The report's frame_kinds per interface, from the messages written (ch1, ch2: BusChannel)."""
    out: dict[str, dict[str, int]] = {}
    for m in messages:
        k = out.setdefault(f"ch{m.channel}", {"data": 0, "fd": 0, "remote": 0, "error": 0, "extended": 0, "frames": 0})
        k["frames"] += 1
        if m.is_error_frame:
            k["error"] += 1
            continue
        k["extended"] += m.is_extended_id
        k["fd"] += m.is_fd
        k["remote"] += m.is_remote_frame
        k["data"] += not (m.is_extended_id or m.is_fd or m.is_remote_frame)
    return out


@pytest.mark.parametrize("seed", [1, 2])
def test_an_mf4_bus_log_is_read_with_the_counts_written(tmp_path, seed, capsys):
    import can  # before asammdf: asammdf imports can, whose MF4 writer then finds asammdf half imported

    pytest.importorskip("asammdf")
    messages = _messages(seed)
    path = tmp_path / "bus.mf4"
    writer = can.MF4Writer(str(path))
    for m in messages:
        writer.on_message_received(m)
    writer.stop()
    report = tmp_path / "report.json"
    assert main(["analyze", str(path), "--json", str(report)]) == 0
    doc = json.loads(report.read_text())
    t = doc["timing"]
    assert doc["format"] == "mf4"
    assert t["frames"] == len(messages) and t["unreadable_lines"]["count"] == 0
    got = {name: {**r["frame_kinds"], "frames": r["frames"]} for name, r in t["interfaces"].items()}
    assert got == _expected(messages)


def test_an_mf4_log_without_asammdf_names_the_extra(tmp_path, monkeypatch, capsys):
    # asammdf made unimportable (a None in sys.modules fails the import), whether or not it is installed
    for name in [m for m in sys.modules if m == "asammdf" or m.startswith("asammdf.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "asammdf", None)
    path = tmp_path / "logger.mf4"
    path.write_bytes(MDF_HEAD)
    assert main(["analyze", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "pip install 'wmr-hil[mf4]'" in err[0] and str(path) in err[0]
