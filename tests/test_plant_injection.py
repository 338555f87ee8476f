"""Each injection of the plant, its effect on the wire and its record in the MCAP part; lockstep
determinism; bad input; clean shut-down."""

import itertools
import json
import signal
import socket
import subprocess
import sys
import time

import pytest
from canopen_master import ROOT, Master, PlantUnderTest, enable
from mcap.reader import make_reader

from bus.cia402 import State, decode_state
from bus.codecs import codecs_from_od
from bus.object_dictionary import load_od

CODEC = codecs_from_od(load_od(1), (1, 2))
OFF = "disturbance.kind='none'"


def run_plant(tmp_path, *overrides, cycles=10, torques=(0, 0), window_s=0.03):
    """Start a plant with ``overrides``, enable both drives, run ``cycles`` SYNCs without waiting
    for TPDOs, each frame counted to the SYNC whose ``window_s`` it came in; returns (frames seen on
    the bus after the first SYNC, summary, injection records)."""
    plant = PlantUnderTest(tmp_path, OFF, *overrides)
    master = Master(plant)
    try:
        for node in master.nodes.values():
            node.sdo[0x6060].raw = 10
            node.sdo[0x2003].raw = 1_000_000
        master.nmt_start()
        time.sleep(0.05)
        while plant.listener.recv(0.0) is not None:
            pass
        frames = []
        for i in range(cycles):
            cw = (0x06, 0x07)[i] if i < 2 else 0x0F
            for n, t in zip((1, 2), torques):
                master.rpdo(n, cw, t)
            t_sync = time.monotonic()
            master.sync(wait=False)
            end = t_sync + window_s
            while time.monotonic() < end:
                msg = plant.listener.recv(max(0.0, end - time.monotonic()))
                if msg is not None:
                    frames.append((time.monotonic() - t_sync, i, msg.arbitration_id, bytes(msg.data)))
    finally:
        master.close()
        summary = plant.stop()
    return frames, summary, read_topic(plant.part, "/plant/injection")


def read_topic(path, topic):
    with open(path, "rb") as fh:
        return [json.loads(m.data) for _, _, m in make_reader(fh).iter_messages(topics=[topic])]


def plant_part(tmp_path):
    """The plant's MCAP part of the (one) run in ``tmp_path``."""
    (part,) = tmp_path.glob("*.mcap")
    return part


def _ns(stamp) -> int:
    return stamp["sec"] * 1_000_000_000 + stamp["nsec"]


def tpdos(frames):
    return [f for f in frames if f[2] in (0x181, 0x182)]


def test_no_injection_baseline(tmp_path):
    frames, summary, inj = run_plant(tmp_path)
    assert len(tpdos(frames)) == 20 and inj == []
    assert summary["syncs"] == 10 and summary["faulted"] == []


def test_drop_tx(tmp_path):
    frames, _, inj = run_plant(tmp_path, "injection.drop_tx=1.0")
    assert tpdos(frames) == []
    assert sum(r["kind"] == "drop_tx" and r["can_id"] in (0x181, 0x182) for r in inj) == 20


def test_duplicate_tx(tmp_path):
    frames, _, inj = run_plant(tmp_path, "injection.duplicate_tx=1.0")
    assert len(tpdos(frames)) == 40
    assert sum(r["kind"] == "duplicate_tx" for r in inj) >= 20


def test_reorder_tx(tmp_path):
    frames, _, _ = run_plant(tmp_path, "injection.reorder_tx=1.0")
    per_sync = {}
    for _, i, can_id, _ in tpdos(frames):
        per_sync.setdefault(i, []).append(can_id)
    assert all(ids == [0x182, 0x181] for ids in per_sync.values()) and len(per_sync) == 10


def test_corrupt_tx_flips_one_byte(tmp_path):
    frames, _, inj = run_plant(tmp_path, "injection.corrupt_tx=1.0", cycles=3)
    first = [f for f in tpdos(frames) if f[1] == 0]
    for _, _, _can_id, data in first:
        # at the first SYNC in operational (physics time 0) the pending shutdown command took effect
        expected = CODEC.encode_tpdo(0x0221, 0, 0)
        assert sum(a != b for a, b in zip(data, expected)) == 1, (data.hex(), expected.hex())
    assert any(r["kind"] == "corrupt_tx" for r in inj)


def test_latency_and_jitter_tx(tmp_path):
    run_plant(tmp_path, "injection.latency_tx_us=5000", "injection.jitter_tx_us=3000",
                             "injection.jitter='uniform'", cycles=20)
    # measured on the plant's own clock (its MCAP part), not the wall clock: the k-th SYNC it
    # received → the TPDOs it sent for it (the 2k-th and (2k+1)-th). A frame leaves at the earliest
    # 5 ms after its SYNC, whatever the host's load; the jitter spreads them. No upper bound: a
    # loaded host may send any frame late.
    records = read_topic(plant_part(tmp_path), "/can/frames")
    syncs = [_ns(r["header"]["stamp"]) for r in records if r["id"] == 0x80 and r["direction"] == "rx"]
    sent = [_ns(r["header"]["stamp"]) for r in records if r["id"] in (0x181, 0x182) and r["direction"] == "tx"]
    assert len(syncs) == 20 and len(sent) == 40
    delays = [(t - syncs[k // 2]) * 1e-9 for k, t in enumerate(sent)]
    assert min(delays) >= 0.005                       # fixed 5 ms
    assert max(delays) - min(delays) > 0.001          # jitter spreads them


def test_drop_rx_loses_syncs(tmp_path):
    frames, summary, inj = run_plant(tmp_path, "injection.drop_rx=1.0")
    assert len(tpdos(frames)) == 2                    # only the first SYNC (it activates the injection)
    assert summary["syncs"] == 1
    assert any(r["kind"] == "drop_rx" and r["can_id"] == 0x80 for r in inj)


def test_corrupt_rx_is_survived(tmp_path):
    _, summary, inj = run_plant(tmp_path, "injection.corrupt_rx=1.0", cycles=10)
    assert any(r["kind"] == "corrupt_rx" for r in inj)
    assert summary["syncs"] >= 9                      # a SYNC with a flipped counter is still a SYNC


def test_babbling_node(tmp_path):
    frames, _summary, inj = run_plant(tmp_path, "injection.babble_id=0x123", "injection.babble_rate_hz=2000",
                                     cycles=10)
    babble = [f for f in frames if f[2] == 0x123]
    # counted on the plant's own clock, not the wall clock: every babble frame the plant logged as
    # sent is on the bus in order (its first byte counts them), and never more than 2000 frames/s
    # of the plant's time between its first and last one
    sent = [(r["header"]["stamp"], r["data"]) for r in read_topic(plant_part(tmp_path), "/can/frames")
            if r["id"] == 0x123 and r["direction"] == "tx"]
    assert babble and [f[3][0] for f in babble] == [n & 0xFF for n in range(len(babble))]
    assert len(sent) >= len(babble) and [bytes(d) for _, d in sent[:len(babble)]] == [f[3] for f in babble]
    span_s = (_ns(sent[-1][0]) - _ns(sent[0][0])) * 1e-9
    # n frames at 0.5 ms spacing span ≥ (n − 1) × 0.5 ms of schedule; a record's stamp is taken
    # after its send, so the first one may be late by a loop pass: 5 % + 2 frames of slack (a
    # babbler at twice the rate fails)
    assert len(sent) <= 1.05 * 2000 * span_s + 2
    answers = [r for r in read_topic(plant_part(tmp_path), "/can/frames")
               if r["id"] in (0x181, 0x182) and r["direction"] == "tx"]
    assert len(answers) == 20                         # the drives keep answering every SYNC
    assert any(r["kind"] == "babble_start" for r in inj)


def test_drive_fault_at_a_time(tmp_path):
    frames, summary, inj = run_plant(tmp_path, "injection.drive_fault_node=2", "injection.drive_fault_time_s=0.01")
    emcy = [f for f in frames if f[2] == 0x82]
    assert emcy and emcy[0][3][:2] == b"\x00\x50"     # EMCY 0x5000 device fault
    assert summary["faulted"] == [2]
    last = [f for f in tpdos(frames) if f[2] == 0x182][-1]
    assert decode_state(int.from_bytes(last[3][:2], "little")) == State.FAULT
    assert any(r["kind"] == "drive_fault" for r in inj)


def test_stop_tpdo(tmp_path):
    frames, _, _inj = run_plant(tmp_path, "injection.stop_tpdo_node=1", "injection.stop_tpdo_time_s=0.008")
    ids = [(i, can_id) for _, i, can_id, _ in tpdos(frames)]
    assert (9, 0x182) in ids and (9, 0x181) not in ids and (0, 0x181) in ids


def test_wire_time_emulation_and_arbitration(tmp_path):
    frames, _, _ = run_plant(tmp_path, "injection.wire_bitrate=125000", cycles=10)
    by_sync = {}
    for dt, i, can_id, _ in tpdos(frames):
        by_sync.setdefault(i, []).append((dt, can_id))
    firsts, seconds = [], []
    for i, got in by_sync.items():
        if i == 0:
            continue  # the first SYNC is handled before the wire is active
        (t1, id1), (t2, id2) = got
        assert (id1, id2) == (0x181, 0x182)           # arbitration: lower id first
        firsts.append(t1)
        seconds.append(t2)
    # SYNC (55 bits) then two 8-byte TPDOs (111 bits each) at 125 kbit/s: floors that must hold
    # whatever the wake-up jitter of either process (the exact schedule: test_wire_schedule_*)
    assert min(firsts) >= (55 + 111) / 125000
    assert min(seconds) >= (55 + 2 * 111) / 125000


def test_wire_schedule_is_exact():
    import can

    from plant_emulator.config import InjectionConfig
    from plant_emulator.wire import PlantWire

    bus = can.Bus(interface="virtual", channel=f"wire-{time.monotonic_ns()}")
    sent, handled = [], []
    wire = PlantWire(bus, InjectionConfig(wire_bitrate=125000), 1, lambda *a: None,
                     lambda can_id, data, now, held: sent.append((can_id, now, held)))
    wire.active = True
    sync = can.Message(arbitration_id=0x80, data=b"\x01", is_extended_id=False)
    assert wire.admit(sync, 0) is None                 # on the wire now, not yet received
    wire.send(0x182, bytes(8), 0)                      # queued at the same instant …
    wire.send(0x181, bytes(8), 0)
    while (due := wire.next_due_ns()) is not None:
        handled += [(m.arbitration_id, due) for m in wire.pump(due)]
    bus.shutdown()
    # … arbitration: 0x080, then 0x181 before 0x182; each holds the wire for its bits at 125 kbit/s
    assert handled == [(0x80, 440_000)]
    # handed to the wire at 0: each was held until its last bit was out
    first, second = 440_000 + 888_000, 440_000 + 2 * 888_000
    assert sent == [(0x181, first, first), (0x182, second, second)]


def test_lockstep_is_deterministic(tmp_path):
    runs = []
    for k in range(2):
        (tmp_path / str(k)).mkdir()
        # a window of 0.2 s: a plant the host stalled past 30 ms answered into the next SYNC's window
        frames, _, _ = run_plant(tmp_path / str(k), "disturbance.kind='paper'", cycles=30, torques=(150, -120),
                                 window_s=0.2)
        runs.append([(i, can_id, data) for _, i, can_id, data in tpdos(frames)])
    assert len(runs[0]) == 60 and runs[0] == runs[1]


def test_bad_input_is_counted_and_survived(tmp_path):
    import can

    plant = PlantUnderTest(tmp_path, OFF)
    try:
        send = plant.listener.send
        send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))      # unknown id
        send(can.Message(arbitration_id=0x201, data=b"\x0f\x00\x10", is_extended_id=False))  # RPDO short
        send(can.Message(arbitration_id=0x080, data=b"\x01\x02\x03", is_extended_id=False))  # SYNC long
        send(can.Message(arbitration_id=0x000, data=b"\x01", is_extended_id=False))       # NMT short
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        raw.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
        raw.sendto(b"\xde\xad\xbe\xef not msgpack", (plant.group, plant.port))             # garbage datagram
        raw.close()
        time.sleep(0.1)
        master = Master(plant)  # after the garbage: canopen's Notifier thread dies on an unreadable datagram
        enable(master)
        assert decode_state(master.statusword(1)) == State.OPERATION_ENABLED  # still serving
        assert master.nodes[1].sdo[0x2010][1].raw == 1     # the short RPDO, counted by drive 1
        master.close()
    finally:
        summary = plant.stop()
    assert summary["unknown_id"] == 1
    assert summary["malformed"] >= 4
    log = read_topic(plant.part, "/plant/log")
    assert any("RPDO1 with 3 bytes" in r["message"] for r in log)


def test_sigterm_finishes_the_mcap_part(tmp_path):
    plant = PlantUnderTest(tmp_path, OFF)
    master = Master(plant)
    enable(master)
    master.close()
    plant.proc.send_signal(signal.SIGTERM)
    _out, err = plant.proc.communicate(timeout=20)
    plant.listener.shutdown()
    assert plant.proc.returncode == 0 and "stopped by SIGTERM" in err
    with open(plant.part, "rb") as fh:
        summary = make_reader(fh).get_summary()
    counts = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
    assert counts["/plant/truth"] == 3 and counts["/can/frames"] > 6


def test_invalid_scenario_is_refused(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[injection]\ndrop_tx = 2.0\n")
    r = subprocess.run([sys.executable, "-m", "tools.cli", "plant", "--scenario", str(bad)], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip() == "wmr-hil plant: injection.drop_tx = 2.0 is outside the allowed range [0.0, 1.0]"


@pytest.mark.parametrize("mode", ["realtime"])
def test_realtime_latches_at_sync_arrival(tmp_path, mode):
    plant = PlantUnderTest(tmp_path, OFF, mode=mode)
    master = Master(plant)
    try:
        enable(master)
        stamps = []
        for _ in range(20):
            master.cycle(0x0F, (300, 300))
            stamps.append(master.last()[1][3])
            time.sleep(0.004)
    finally:
        master.close()
        plant.stop()
    gaps = [(b - a) & 0xFFFF for a, b in itertools.pairwise(stamps)]
    # real time: the latch stamps follow the SYNC arrivals (≥ 4 ms apart), not a fixed 2000 µs
    assert min(gaps) >= 4000 and len(set(gaps)) > 1
    truth = read_topic(plant.part, "/plant/truth")
    assert truth[-1]["t"] >= 0.08 and truth[-1]["v"] > 0
    # 300 ‰ of 1 N·m per wheel, K_t = 0.1 N·m/A, gear 1: 3 A each; 1 Ω windings: 2 · 3² · 1 = 18 W
    assert truth[-1]["motor_current_a"] == pytest.approx([3.0, 3.0])
    assert truth[-1]["copper_loss_w"] == pytest.approx(18.0)


def test_the_wire_says_how_long_it_held_a_sent_frame():
    """A TPDO delayed by an injected tx latency goes out with that hold (``on_sent``'s ``held_ns``),
    not the pump's own lateness, and one held back to reorder it with the time it was held; a frame
    sent straight through carries none."""
    import can

    from plant_emulator.config import InjectionConfig
    from plant_emulator.wire import PlantWire

    bus = can.Bus(interface="virtual", channel=f"wire-tx-held-{time.monotonic_ns()}")
    try:
        sent = []
        wire = PlantWire(bus, InjectionConfig(latency_tx_us=800.0), 1, lambda *a: None,
                         lambda can_id, data, now, held: sent.append((can_id, now, held)))
        wire.send(0x181, bytes(8), 0)                  # not active yet: straight through
        wire.active = True
        wire.send(0x182, bytes(8), 1_000_000)
        wire.pump(1_000_000 + 800_000 - 1)
        wire.pump(1_000_000 + 800_000 + 300_000)       # the pump runs 0.3 ms after it was due
        assert sent == [(0x181, 0, None), (0x182, 2_100_000, 800_000)]
        # reordered: the first frame held back until the next one went out, 1.5 ms later
        sent.clear()
        wire = PlantWire(bus, InjectionConfig(reorder_tx=1.0), 1, lambda *a: None,
                         lambda can_id, data, now, held: sent.append((can_id, now, held)))
        wire.active = True
        wire.send(0x181, bytes(8), 1_000_000)
        wire.send(0x182, bytes(8), 2_500_000)
        assert sent == [(0x182, 2_500_000, None), (0x181, 2_500_000, 1_500_000)]
    finally:
        bus.shutdown()


def test_the_wire_says_how_long_it_was_to_hold_a_received_frame():
    """A SYNC held by an injected rx latency (and by the wire's bit time) carries that hold, not the
    pump's own lateness; a frame the wire did not hold carries none."""
    import can

    from plant_emulator.config import InjectionConfig
    from plant_emulator.wire import PlantWire

    bus = can.Bus(interface="virtual", channel=f"wire-held-{time.monotonic_ns()}")
    try:
        for cfg, hold in ((InjectionConfig(latency_rx_us=500.0), 500_000),
                          (InjectionConfig(latency_rx_us=500.0, wire_bitrate=125000), 500_000 + 440_000)):
            wire = PlantWire(bus, cfg, 1, lambda *a: None, lambda *a: None)
            wire.active = True
            sync = can.Message(arbitration_id=0x80, data=b"\x01", is_extended_id=False)
            assert wire.admit(sync, 1_000_000) is None
            late = 1_000_000 + hold + 300_000          # the pump runs 0.3 ms after the frame was due
            assert wire.pump(1_000_000 + hold - 1) == []
            got = wire.pump(late) if cfg.wire_bitrate == 0 else wire.pump(late) + wire.pump(late)
            assert got == [sync] and wire.held_ns(sync) == hold and wire.held_ns(sync) is None
        plain = PlantWire(bus, InjectionConfig(), 1, lambda *a: None, lambda *a: None)
        frame = can.Message(arbitration_id=0x80, data=b"\x01", is_extended_id=False)
        assert plain.admit(frame, 0) is frame and plain.held_ns(frame) is None
    finally:
        bus.shutdown()
