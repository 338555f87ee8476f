"""CPU per simulated second of a lockstep bench case (issue: campaign throughput). Prints a JSON report.

The standard campaign case (paper scenario, 500 Hz, lockstep) at each log level, and the in-process
digital simulation of the same case (``wmr-hil simulate --mode digital``, the same controller and
physics, no CAN, no log): CPU of every process the command starts (``RUSAGE_CHILDREN``), start-up
cancelled by differencing a long and a short run (the simulation's long one ten times longer: it
costs ~1/20 as much), rounds in A B … B A order so that a drift of the
shared host's speed falls on every variant alike. The figure to quote is each level's ratio to the
simulation, measured in the same round. Each bench case's CPU is also split by process (the
summary's ``cpu_s``: plant, firmware, launcher), differenced the same way.

The transport's floor, measured in the same run: two processes exchange a lockstep cycle's five
frames (SYNC and two RPDOs one way, two TPDOs back) for ``--floor-cycles`` cycles, each frame sent
and received (a) by python-can's own ``UdpMulticastBus`` with a ``can.Message`` each, (b) by this
project's bus (``bus.udp_multicast``: ``recv_frame`` and ``send_data``, as the bench's nodes use
it), (c) as raw datagrams of the same size with no message at all; CPU of both processes per cycle, and per simulated
second at 500 Hz. From it and the simulation, the least a bench case could cost (``least_cost``:
the simulation's work plus the floor, as a ratio to the simulation the targets cannot go below)
and what each log level spends above it; and, with the simulation at 1 kHz, the most real-time
factor a lockstep cycle at 1 kHz could reach over each transport (``rtf_bound``).

Where the plant's and the firmware's Python time goes, by bucket: one full-log case of
``--profile-s`` simulated seconds sampled by py-spy (``pip install py-spy``; the figure is left out
without it), only samples holding the GIL (Python time: a send's or a receive's system call is not
in them) inside each process's cyclic loop; a sample counts to the bucket of its innermost frame in
the project's code (a call into orjson from the log writer is logging's).

    python benchmarks/casecpu_benchmarks.py [--rounds 2] [--long 12] [--short 2] [--profile-s 20] [--json FILE]
"""

from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

_sys.path.insert(0, str(_Path(__file__).resolve().parent))

import argparse
import json
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from report import emit

ROOT = Path(__file__).resolve().parent.parent
LEVELS = ("full", "summary", "minimal")


PROCESSES = ("plant", "firmware", "launcher")
# a sample's bucket: the first of these its innermost project frame's file starts with; the rest of a
# process's loop (its cycle's own logic: firmware_sim/, the plant's process, drives, wire, injections) is "cycle"
BUCKETS = (("transport", ("bus/udp_multicast.py", "bus/lockstep_notice.py", "bus/frame.py", "bus/transport.py")),
           ("codecs", ("bus/",)),
           ("logging", ("runlog/", "firmware_sim/records.py")),
           ("physics", ("plant_emulator/robot.py", "plant_emulator/drivetrain.py", "plant_emulator/disturbances.py",
                        "plant_emulator/world.py", "plant_emulator/encoder.py")),
           ("controller", ("controller/",)))
LOOPS = {"plant": "PlantProcess.run (plant_emulator/process.py", "firmware": "Firmware._loop (firmware_sim/firmware.py"}


def cpu_s(cmd: list[str]) -> float:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def bench_cpu_s(cmd: list[str], summary: Path) -> tuple[float, dict[str, float]]:
    """The command's CPU [s] and the bench summary's split of it by process."""
    total = cpu_s([*cmd, "--json", str(summary)])
    split = json.loads(summary.read_text())["cpu_s"]
    return total, {p: split[p] for p in PROCESSES}


def _floor_peer(kind: str, group: str, port: int, cycles: int, first: bool, out) -> None:
    """One end of the floor's exchange: ``first`` sends 3 frames and awaits 2, the other the reverse."""
    import os
    import socket

    import can

    from bus.udp_multicast import UdpMulticastBus

    sends, takes = (3, 2) if first else (2, 3)
    if kind == "python-can":
        bus = can.Bus(interface="udp_multicast", channel=group, port=port, hop_limit=0, receive_own_messages=False)
        msg = can.Message(arbitration_id=0x181 if first else 0x201, data=bytes(8), is_extended_id=False)
        own = 0x181 if first else 0x201

        def send() -> None:
            bus.send(can.Message(arbitration_id=msg.arbitration_id, data=msg.data, is_extended_id=False))

        def take() -> None:
            while True:   # python-can hands a node its own frames back (#1349): skip them
                got = bus.recv(5.0)
                if got is None:
                    raise RuntimeError("floor: no frame within 5 s")
                if got.arbitration_id != own:
                    return
    elif kind == "project":
        bus = UdpMulticastBus(group, port)
        can_id = 0x181 if first else 0x201
        data = bytes(8)

        def send() -> None:
            bus.send_data(can_id, data)

        def take() -> None:
            if bus.recv_frame(5.0) is None:
                raise RuntimeError("floor: no frame within 5 s")
    else:
        bus = UdpMulticastBus(group, port)   # its sockets and filter; raw datagrams through them
        payload = b"\0" * 120   # a python-can datagram's size
        tx, rx = bus._tx, bus._rx   # the floor below the bus API, on purpose
        rx.setblocking(True)
        rx.settimeout(5.0)

        def send() -> None:
            tx.send(payload)

        def take() -> None:
            rx.recv(4096)
    out.put("ready")
    start = os.times()
    for _ in range(cycles):
        if first:
            for _ in range(sends):
                send()
            for _ in range(takes):
                take()
        else:
            for _ in range(takes):
                take()
            for _ in range(sends):
                send()
    end = os.times()
    out.put((end.user - start.user) + (end.system - start.system))
    bus.shutdown()
    _ = socket


def transport_floor(cycles: int) -> dict:
    """CPU per cycle [µs] of both ends of the five-frame exchange, by how frames are handled."""
    import multiprocessing as mp

    from bus.transport import channel_for_run

    ctx = mp.get_context("fork")
    out = {}
    for kind in ("python-can", "project", "raw"):
        group, port = channel_for_run(f"casecpu-floor-{kind}-{time.time_ns()}")
        q = ctx.Queue()
        second = ctx.Process(target=_floor_peer, args=(kind, group, port, cycles, False, q))
        second.start()
        assert q.get(timeout=30) == "ready"
        first = ctx.Process(target=_floor_peer, args=(kind, group, port, cycles, True, q))
        first.start()
        assert q.get(timeout=30) == "ready"
        cpu = q.get(timeout=600) + q.get(timeout=600)
        first.join()
        second.join()
        out[kind] = {"cpu_us_per_cycle": round(cpu / cycles * 1e6, 1),
                     "cpu_ms_per_simulated_s_at_500_hz": round(cpu / cycles * 500 * 1e3, 1)}
    return out


def least_cost(simulate_ms: float, floor: dict, levels: dict[str, float]) -> dict:
    """The least a bench case could cost [ms CPU per simulated s at 500 Hz], by the transport under it
    (``project``: this project's bus; ``raw``: datagrams with no frame handling at all): the
    simulation's work (controller and physics, done either way) plus that transport's floor (a
    cycle's five frames, both ends, nothing else); its ratio to the simulation, which no level's
    ratio can go below whatever else is cut; and what each level spends above it (the cycles' own
    logic, the log, the launcher's post-run read). ``levels``: each level's median [ms/s]."""
    out = {}
    for kind in ("project", "raw"):
        least = simulate_ms + floor[kind]["cpu_ms_per_simulated_s_at_500_hz"]
        out[kind] = {"least_ms_per_simulated_s": round(least, 1),
                     "least_ratio_to_simulate": round(least / simulate_ms, 2),
                     "above_least_ms_per_simulated_s": {v: round(ms - least, 1) for v, ms in levels.items()}}
    return out


def _bucket(frames: list[str]) -> str:
    """The bucket of one sampled stack (outermost frame first), by its innermost project frame."""
    for frame in reversed(frames):
        where = frame.rpartition("(")[2]
        if where.startswith(("bus/", "runlog/", "controller/", "plant_emulator/", "firmware_sim/")):
            return next((name for name, prefixes in BUCKETS if where.startswith(prefixes)), "cycle")
    return "cycle"


def profile_buckets(seconds: float, out: Path) -> dict | None:
    """Shares [%] of the plant's and the firmware's GIL-holding samples in their loops, by bucket;
    None without py-spy."""
    spy = shutil.which("py-spy") or shutil.which("py-spy", path=str(Path(sys.executable).parent))
    if spy is None:
        return None
    raw = out / "profile.txt"
    subprocess.run([spy, "record", "--gil", "--subprocesses", "--format", "raw", "--rate", "500", "-o", str(raw),
                    "--", *bench("full", seconds, out / "profiled")], cwd=ROOT, check=True, capture_output=True)
    counts = {p: {} for p in LOOPS}
    for line in raw.read_text().splitlines():
        stack, _, n = line.rpartition(" ")
        frames = stack.split(";")
        for proc, loop in LOOPS.items():
            at = next((i for i, f in enumerate(frames) if f.startswith(loop)), None)
            if at is not None:
                bucket = _bucket(frames[at:])
                counts[proc][bucket] = counts[proc].get(bucket, 0) + int(n)
    return {proc: {"samples": sum(c.values()),
                   "percent": {b: round(100 * k / max(1, sum(c.values())), 1)
                               for b, k in sorted(c.items(), key=lambda kv: -kv[1])}}
            for proc, c in counts.items()}


def bench(level: str, duration: float, out: Path) -> list[str]:
    return [sys.executable, "-m", "tools.cli", "bench", "--mode", "lockstep", "--transport", "udp_multicast",
            "--quiet", "--rate", "500", "--duration", str(duration), "--log", level, "--out", str(out)]


def simulate(duration: float, rate_hz: int = 500) -> list[str]:
    return [sys.executable, "-m", "tools.cli", "simulate", "--mode", "digital", "--set",
            f"simulation.sample_rate={rate_hz}", "--duration", str(duration)]


def rtf_bound(simulate_ms_at_1khz: float, floor: dict) -> dict:
    """The most real-time factor a lockstep cycle at 1 kHz could reach, by the transport under it:
    the two processes run one after the other, so a cycle takes at least the simulation's work of
    one cycle [µs: its ms CPU per simulated s at 1 kHz] plus the floor's five frames [µs CPU]."""
    out = {}
    for kind in ("project", "raw"):
        least_us = simulate_ms_at_1khz + floor[kind]["cpu_us_per_cycle"]
        out[kind] = {"least_cycle_us": round(least_us, 1), "real_time_factor_at_most": round(1000.0 / least_us, 2)}
    return out


def per_sim_second(make, long_s: float, short_s: float) -> float:
    return (cpu_s(make(long_s)) - cpu_s(make(short_s))) / (long_s - short_s)


def bench_per_sim_second(level: str, long_s: float, short_s: float, out: Path) -> tuple[float, dict[str, float]]:
    """A bench case's CPU per simulated second [s/s], in total and by process."""
    (lt, lp), (st, sp) = (bench_cpu_s(bench(level, d, out / f"{d:g}"), out / f"{d:g}.json") for d in (long_s, short_s))
    span = long_s - short_s
    return (lt - st) / span, {p: (lp[p] - sp[p]) / span for p in PROCESSES}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--long", type=float, default=12.0)
    ap.add_argument("--short", type=float, default=2.0)
    ap.add_argument("--floor-cycles", type=int, default=20000)
    ap.add_argument("--profile-s", type=float, default=20.0)
    ap.add_argument("--json")
    a = ap.parse_args()
    variants = ["simulate", *LEVELS]
    got: dict[str, list[float]] = {v: [] for v in variants}
    ratios: dict[str, list[float]] = {v: [] for v in LEVELS}
    by_process: dict[str, dict[str, list[float]]] = {v: {p: [] for p in PROCESSES} for v in LEVELS}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(a.rounds):
            order = variants if r % 2 == 0 else variants[::-1]
            this = {}
            for v in order:
                if v == "simulate":
                    # the simulation costs ~1/20 of a case: ten times the simulated time, so that its
                    # difference stands well above the start-ups' noise (±0.1 s CPU)
                    this[v] = per_sim_second(simulate, a.long * 10, a.short)
                else:
                    this[v], split = bench_per_sim_second(v, a.long, a.short, Path(tmp) / v)
                    for p in PROCESSES:
                        by_process[v][p].append(split[p])
                got[v].append(this[v])
            for v in LEVELS:
                ratios[v].append(this[v] / this["simulate"])
        profile = profile_buckets(a.profile_s, Path(tmp))
    sim_1khz = per_sim_second(lambda d: simulate(d, 1000), a.long * 10, a.short) * 1e3
    floor = transport_floor(a.floor_cycles)
    medians = {v: statistics.median(xs) * 1e3 for v, xs in got.items()}
    emit({"case": "paper scenario, 500 Hz, lockstep", "long_s": a.long, "short_s": a.short, "rounds": a.rounds,
          "cpu_ms_per_simulated_s": {v: [round(x * 1e3, 1) for x in xs] for v, xs in got.items()},
          "ratio_to_simulate": {v: [round(x, 1) for x in xs] for v, xs in ratios.items()},
          "median_ratio_to_simulate": {v: round(statistics.median(xs), 1) for v, xs in ratios.items()},
          "cpu_ms_per_simulated_s_by_process": {v: {p: [round(x * 1e3, 1) for x in xs] for p, xs in ps.items()}
                                                for v, ps in by_process.items()},
          "profile_buckets": profile, "transport_floor": floor,
          "least_cost": least_cost(medians["simulate"], floor, {v: medians[v] for v in LEVELS}),
          "simulate_1khz_ms_per_simulated_s": round(sim_1khz, 1), "rtf_bound_1khz": rtf_bound(sim_1khz, floor)},
         a.json)


if __name__ == "__main__":
    main()
