"""The lockstep answer notice (bus/lockstep_notice.py): its datagram, its sockets, and a real
lockstep bench with dropped TPDOs whose firmware waits on no timeout for them.

The bench's oracle is the plant's own log: each SYNC it received (``/can/frames``, rx) opens a
cycle, each ``drop_tx`` of a TPDO it logged (``/plant/injection``) falls into the cycle open at
the time; the firmware must have ended exactly those cycles' waits on the plant's word.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from bus.lockstep_notice import (
    MAGIC,
    NoticeError,
    NoticeReceiver,
    NoticeSender,
    decode,
    encode,
    notice_address,
)
from bus.transport import channel_for_run
from runlog.reader import read_part

ROOT = Path(__file__).resolve().parent.parent


@given(st.one_of(st.none(), st.integers(1, 240)), st.lists(st.integers(0, 0x7FF), max_size=40))
def test_a_notice_decodes_to_what_was_encoded(counter, ids):
    assert decode(encode(counter, ids)) == (counter or 0, frozenset(ids))


@pytest.mark.parametrize("datagram", [b"", b"WMR", b"XXXX\x01\x00", MAGIC + b"\x01\x02\x01\x81",
                                      MAGIC + b"\x01\x01\x01\x81\x00", b"\x00" * 64])
def test_what_is_not_a_notice_decodes_to_none(datagram):
    assert decode(datagram) is None


@pytest.mark.parametrize("spec", ["127.0.0.1:4000", "239.1.2.3", "239.1.2.3:0", "239.1.2.3:70000", "host:1",
                                  "240.0.0.1:4000"])
def test_a_notice_address_must_be_a_multicast_group_and_port(spec):
    with pytest.raises(NoticeError, match="multicast GROUP:PORT"):
        notice_address(spec)


def test_notices_go_from_sender_to_receiver_and_garbage_is_counted():
    group, port = channel_for_run("test-lockstep-notice")
    rx = NoticeReceiver(group, port)
    tx = NoticeSender(group, port)
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    junk.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)  # host-local, as the notices
    try:
        tx.send(7, [0x182, 0x181])
        junk.sendto(b"not a notice", (group, port))
        tx.send(8, [])
        got: list = []
        deadline = time.monotonic() + 5
        while (len(got) < 2 or rx.malformed < 1) and time.monotonic() < deadline:
            assert rx.wait(junk.fileno(), 0.1)[0] is False  # nothing ever comes on that one
            got += rx.take()
        assert got == [(7, frozenset({0x181, 0x182})), (8, frozenset())]
        assert (rx.received, rx.malformed, tx.sent, tx.failed) == (2, 1, 2, 0)
    finally:
        junk.close()
        tx.close()
        rx.close()


def _plant_cycles_with_a_dropped_tpdo(run_mcap: Path) -> int:
    part = read_part(run_mcap)
    cycle, dropped = 0, set()
    for m in sorted(part.messages, key=lambda m: m.log_time):
        topic = part.channels[m.channel_id].topic
        if topic == "/can/frames":
            f = json.loads(m.data)
            if f["source"] == "plant" and f["direction"] == "rx" and f["id"] == 0x080:
                cycle += 1
        elif topic == "/plant/injection":
            inj = json.loads(m.data)
            if inj["kind"] == "drop_tx" and 0x181 <= inj["can_id"] <= 0x1FF:
                dropped.add(cycle)
    assert cycle > 0
    return len(dropped)


def test_a_lockstep_bench_with_dropped_tpdos_waits_on_no_timeout(tmp_path):
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "tools.cli", "bench", "--mode", "lockstep", "--transport",
                        "udp_multicast", "--rate", "500", "--duration", "2", "--set", "injection.drop_tx=0.05",
                        "--quiet", "--out", str(out), "--json", str(tmp_path / "s.json")],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    s = json.loads((tmp_path / "s.json").read_text())
    fw, plant = s["firmware"], s["plant"]
    assert fw["exit_status"] == 0 and fw["t"] == pytest.approx(2.0)
    dropped = _plant_cycles_with_a_dropped_tpdo(out / "run.mcap")
    assert dropped >= 20  # 5 % of ~2000 TPDOs
    # a notice for each SYNC whose answer an injection touched (a dropped heartbeat too) or that lacks
    # a drive's TPDO (before the drives are operational), none for a whole untouched one
    sent = plant["lockstep_notices"]["sent"]
    assert dropped <= sent < plant["syncs"] / 2 and plant["lockstep_notices"]["failed"] == 0
    assert fw["lockstep_notices"] == {"received": sent, "malformed": 0}
    assert fw["tpdo_waits_ended_by_notice"] == dropped
    assert fw["tpdo_wait_timeouts"] == 0


def test_a_seeded_lockstep_case_with_injections_runs_the_same_twice(tmp_path):
    """Drops of frames both ways, drawn per COB-ID: the heartbeats, which go by the wall clock, no
    longer shift the TPDOs' and SYNCs' draws, so two runs of one seeded case are one run (with one
    generator for all, the same case ended 0.04 m or 0.21 m off track). A SYNC the wire dropped is
    answered by a notice too: no wait runs to a timeout, and no two 0.5 s waits in a row trip the
    drives' 1 s lockstep SYNC watchdog (which they did at this seed). (Duplicated TPDOs are not yet
    one run: where the second copy is judged depends on when it is read.)"""
    runs = []
    for i in range(2):
        r = subprocess.run([sys.executable, "-m", "tools.cli", "bench", "--mode", "lockstep", "--transport",
                            "udp_multicast", "--rate", "500", "--duration", "2", "--set", "injection.drop_tx=0.05",
                            "--set", "injection.drop_rx=0.02", "--quiet", "--out", str(tmp_path / f"r{i}"),
                            "--json", str(tmp_path / f"s{i}.json")], cwd=ROOT, capture_output=True, text=True,
                           timeout=120)
        assert r.returncode == 0, r.stdout + r.stderr
        runs.append(json.loads((tmp_path / f"s{i}.json").read_text()))
    a, b = runs
    assert a["metrics"] == b["metrics"]
    tpdo = [{k: v for k, v in s["firmware"].items() if k in ("cycles", "predicted", "missing_tpdo", "stale_tpdo",
                                                               "tpdo_waits_ended_by_notice")} for s in runs]
    assert tpdo[0] == tpdo[1] and tpdo[0]["missing_tpdo"] > 0
    for s in runs:
        assert s["injected"]["drop_rx"] > 0 and s["firmware"]["tpdo_wait_timeouts"] == 0
        assert s["firmware"]["mode"] == "STOPPED" and s["firmware"]["cause"] is None
