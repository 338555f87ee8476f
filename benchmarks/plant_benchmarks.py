"""plant_emulator benchmarks (issue: plant_emulator). Prints a JSON report.

1. Lockstep step time of the plant alone: a SYNC handled in process (two drives, RK4 physics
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
from mcap.reader import make_reader

from bus.transport import channel_for_run, open_udp_multicast
from plant_emulator.process import PlantProcess
from runlog.writer import NullLog, RunLog
from tools.launch import start_plant
from tools.plant_cli import plant_parts
from tools.scenario import Scenario


def _pct(values: list[float]) -> dict:
    v = sorted(values)
    return {"n": len(v), "p50": v[len(v) // 2], "p99": v[int(len(v) * 0.99)], "p999": v[int(len(v) * 0.999)],
            "min": v[0], "max": v[-1]}


def bench_lockstep(n: int = 5000, logging: bool = False) -> dict:
    channel = f"bench-{uuid.uuid4()}"
    bus = can.Bus(interface="virtual", channel=channel)
    master = can.Bus(interface="virtual", channel=channel)
    tmp = tempfile.mkdtemp()
    runlog = RunLog(Path(tmp) / "p.mcap", "plant") if logging else NullLog()
    proc = PlantProcess(plant_parts(Scenario()), bus, runlog)
    proc.boot()
    for d in proc.drives.values():
        d.nmt_state = 0x05
    sent: list[int] = []
    original = proc.link._transmit

    def transmit(can_id, data, now_ns):
        original(can_id, data, now_ns)
        if can_id in (0x181, 0x182):
            sent.append(time.perf_counter_ns())

    proc.link._transmit = transmit
    to_tpdo, whole, drain = [], [], []
    for k in range(n):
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
    runlog.close()
    bus.shutdown()
    master.shutdown()
    return {"sync_to_last_tpdo_us": _pct(to_tpdo), "whole_step_us": _pct(whole),
            "idle_time_logging_us": _pct(drain)}


def bench_realtime(seconds: float, rate_hz: float = 1000.0) -> dict:
    run_id = f"bench-rt-{uuid.uuid4()}"
    group, port = channel_for_run(run_id)
    part = Path(tempfile.mkdtemp()) / "plant.mcap"
    plant = start_plant(["--run-id", run_id, "--transport", "udp_multicast", "--mode", "realtime", "--out", str(part),
                         "--set", "disturbance.kind='none'"], stderr=None)
    bus = open_udp_multicast(group, port)
    bus.send(can.Message(arbitration_id=0, data=b"\x01\x00", is_extended_id=False))
    time.sleep(0.05)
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
        bus.send(can.Message(arbitration_id=0x80, data=bytes([k % 240 + 1]), is_extended_id=False))
        while bus.recv(0.0) is not None:
            pass
    bus.shutdown()
    plant.terminate()
    plant.wait(20)
    spread = []
    with open(part, "rb") as fh:
        for _, _, m in make_reader(fh).iter_messages(topics=["/plant/truth"]):
            rec = json.loads(m.data)
            spread.append((rec["sample_time_ns"] - rec["sync_arrival_ns"]) / 1000.0)
    return {"syncs_sent": k, "latch_minus_arrival_us": _pct(spread)}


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
