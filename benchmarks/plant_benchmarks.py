"""plant_emulator benchmarks (issue: plant_emulator). Prints a JSON report.

1. Lockstep step time of the plant alone: a SYNC handled in process (two drives enabled, so the
   brake is released and every SYNC integrates the physics; the report says how far: RK4 physics
   of one 2 ms period with 4 sub-steps of 0.5 ms… as configured), from the call to the last TPDO
   sent, and the whole step including the physics advance; p50/p99 in µs; MCAP logging on and off.
2. Real-time mode: the plant as a process, a master sending SYNC at 1 kHz over udp_multicast;
   the spread of the latch instants around the SYNC's kernel arrival time stamp, from the
   plant's own MCAP part.

    python benchmarks/plant_benchmarks.py [--seconds S] [--json FILE]
"""

from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

_sys.path.insert(0, str(_Path(__file__).resolve().parent))

import argparse
import json
import tempfile
import time
import uuid
from pathlib import Path

import can
from can.interfaces.virtual import VirtualBus
from mcap.reader import make_reader

from bus.cia402 import CMD_ENABLE_OPERATION, CMD_SHUTDOWN, CMD_SWITCH_ON, MODE_CYCLIC_SYNC_TORQUE, State
from bus.codecs import codecs_from_od
from bus.object_dictionary import load_od
from bus.transport import channel_for_run, open_udp_multicast
from plant_emulator.process import PlantProcess
from runlog.writer import NullLog, RunLog
from tools.bench.launch import start_plant
from tools.bench.plant import plant_setup
from tools.scenario import Scenario

TORQUE_PERMILLE = 50  # a small torque on both wheels in the timed steps: the robot moves


def _pct(values: list[float]) -> dict:
    v = sorted(values)
    return {"n": len(v), "p50": v[len(v) // 2], "p99": v[int(len(v) * 0.99)], "p999": v[int(len(v) * 0.999)],
            "min": v[0], "max": v[-1]}


class _StampedBus(VirtualBus):
    """python-can's virtual bus with the short send the plant's wire takes where a bus has one
    (``bus.transport.data_sender``), stamping when each TPDO1 has gone out into ``sent``."""

    def __init__(self, channel: str, sent: list[int]) -> None:
        super().__init__(channel=channel)
        self.sent = sent

    def send_data(self, can_id: int, data: bytes) -> None:
        self.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
        if can_id in (0x181, 0x182):
            self.sent.append(time.perf_counter_ns())


def bench_lockstep(n: int = 5000, logging: bool = False) -> dict:
    channel = f"bench-{uuid.uuid4()}"
    sent: list[int] = []
    bus = _StampedBus(channel, sent)
    master = can.Bus(interface="virtual", channel=channel)
    tmp = tempfile.mkdtemp()
    runlog = RunLog(Path(tmp) / "p.mcap", "plant") if logging else NullLog()
    proc = PlantProcess(plant_setup(Scenario()), bus, runlog)
    proc.boot()
    for d in proc.drives.values():
        d.nmt_state = 0x05
    nodes = tuple(proc.drives)

    def rpdos(cw: int, torque: int) -> None:
        for node in nodes:
            proc.handle(can.Message(arbitration_id=0x200 + node, data=proc.codec.encode_rpdo(cw, torque),
                                    is_extended_id=False), time.monotonic_ns())

    def sync(k: int) -> None:
        proc.handle(can.Message(arbitration_id=0x80, data=bytes([k % 240 + 1]), is_extended_id=False,
                                timestamp=time.time()), time.monotonic_ns())

    # enable the drives as the firmware does (mode 10, shutdown → switch on → enable operation), so
    # that the brake is released and every timed SYNC integrates one period of physics
    for d in proc.drives.values():
        d.mode = MODE_CYCLIC_SYNC_TORQUE
    for k, cw in enumerate((CMD_SHUTDOWN, CMD_SWITCH_ON, CMD_ENABLE_OPERATION, CMD_ENABLE_OPERATION)):
        rpdos(cw, 0)
        sync(k)
    enabled = all(d.state == State.OPERATION_ENABLED for d in proc.drives.values())
    t_start = proc.world.t
    to_tpdo, whole, drain = [], [], []
    for k in range(n):
        rpdos(CMD_ENABLE_OPERATION, TORQUE_PERMILLE)  # before SYNC k, as on the bus; not timed
        msg = can.Message(arbitration_id=0x80, data=bytes([k % 240 + 1]), is_extended_id=False,
                          timestamp=time.time())
        sent.clear()
        t0 = time.perf_counter_ns()
        proc.handle(msg, time.monotonic_ns())
        t1 = time.perf_counter_ns()
        to_tpdo.append((sent[-1] - t0) / 1000.0)
        whole.append((t1 - t0) / 1000.0)
        t2 = time.perf_counter_ns()
        while runlog.drain(4):  # what the loop does in its idle time, between SYNCs
            pass
        drain.append((time.perf_counter_ns() - t2) / 1000.0)
        while master.recv(0.0) is not None:
            pass
    physics_s = proc.world.t - t_start
    faulted = [n for n, d in proc.drives.items() if d.state != State.OPERATION_ENABLED]
    runlog.close()
    bus.shutdown()
    master.shutdown()
    if not enabled or faulted or physics_s <= 0:
        raise SystemExit(f"lockstep benchmark: drives not enabled throughout ({faulted}) or physics did not run "
                         f"(world advanced {physics_s} s)")
    return {"sync_to_last_tpdo_us": _pct(to_tpdo), "whole_step_us": _pct(whole),
            "idle_time_logging_us": _pct(drain), "physics_advanced_s": round(physics_s, 6)}


def bench_realtime(seconds: float, rate_hz: float = 1000.0) -> dict:
    run_id = f"bench-rt-{uuid.uuid4()}"
    group, port = channel_for_run(run_id)
    part = Path(tempfile.mkdtemp()) / "plant.mcap"
    plant = start_plant(["--run-id", run_id, "--transport", "udp_multicast", "--mode", "realtime", "--out", str(part),
                         "--set", "disturbance.kind='none'"], stderr=None)
    bus = open_udp_multicast(group, port)
    bus.send(can.Message(arbitration_id=0, data=b"\x01\x00", is_extended_id=False))
    for node in (1, 2):  # SDO expedited download 0x6060 = 10 (cyclic synchronous torque)
        bus.send(can.Message(arbitration_id=0x600 + node, data=bytes([0x2F, 0x60, 0x60, 0, 10, 0, 0, 0]),
                             is_extended_id=False))
    time.sleep(0.05)
    codec = codecs_from_od(load_od(1), (1, 2))
    enable = (CMD_SHUTDOWN, CMD_SWITCH_ON, CMD_ENABLE_OPERATION)
    period = int(1e9 / rate_hz)
    next_ns = time.monotonic_ns()
    end = next_ns + int(seconds * 1e9)
    k = 0
    while next_ns < end:
        next_ns += period
        while time.monotonic_ns() < next_ns:
            rest = (next_ns - time.monotonic_ns()) / 1e9
            if rest > 0.0002:
                time.sleep(rest - 0.0001)
        k += 1
        # RPDOs before each SYNC: the drives walk to OPERATION ENABLED, the brake is released
        cw, torque = (enable[k - 1], 0) if k <= len(enable) else (CMD_ENABLE_OPERATION, TORQUE_PERMILLE)
        for node in (1, 2):
            bus.send(can.Message(arbitration_id=0x200 + node, data=codec.encode_rpdo(cw, torque),
                                 is_extended_id=False))
        bus.send(can.Message(arbitration_id=0x80, data=bytes([k % 240 + 1]), is_extended_id=False))
        while bus.recv(0.0) is not None:
            pass
    bus.shutdown()
    plant.terminate()
    plant.wait(20)
    spread, physics_t = [], []
    with open(part, "rb") as fh:
        for _, _, m in make_reader(fh).iter_messages(topics=["/plant/truth"]):
            rec = json.loads(m.data)
            spread.append((rec["sample_time_ns"] - rec["sync_arrival_ns"]) / 1000.0)
            physics_t.append(rec.get("t", 0.0))
    if not physics_t or max(physics_t) <= 0:
        raise SystemExit("real-time benchmark: the plant's physics did not run (drives not enabled?)")
    return {"syncs_sent": k, "latch_minus_arrival_us": _pct(spread), "physics_time_s": round(max(physics_t), 3)}


from report import emit  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--json")
    args = ap.parse_args()
    report = {"lockstep_no_logging": bench_lockstep(), "lockstep_logging": bench_lockstep(logging=True),
              "realtime_1khz": bench_realtime(args.seconds)}
    emit(report, args.json)


if __name__ == "__main__":
    main()
