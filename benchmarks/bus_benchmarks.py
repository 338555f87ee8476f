"""bus/ benchmarks (issue: bus/). Prints a JSON report.

1. Encode + decode of one control cycle's frames (SYNC, 2 × RPDO1, 2 × TPDO1) in µs:
   the struct codecs of ``bus.codecs`` vs canopen's PDO API vs cantools with the exported DBC.
2. Raw python-can ping-pong round trip between two processes on udp_multicast (hop limit 0),
   p50/p99: the floor the lockstep bench is held against.

    python benchmarks/bus_benchmarks.py [--rounds N] [--json FILE]
"""

from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

_sys.path.insert(0, str(_Path(__file__).resolve().parent))

import argparse
import time
import uuid

import canopen
import cantools

from bus.codecs import codecs_from_od, encode_sync
from bus.dbc import dbc_text
from bus.object_dictionary import load_od
from bus.transport import channel_for_run
from tools.bench.udp_echo import measure_ping_pong


def _per_cycle_us(fn, n: int = 20000) -> float:
    fn()
    t0 = time.perf_counter()
    for i in range(n):
        fn(i)
    return (time.perf_counter() - t0) / n * 1e6


def bench_codecs() -> dict:
    codec = codecs_from_od(load_od(1), (1, 2))

    def struct_cycle(i: int = 0) -> None:
        codec.decode(0x80, encode_sync(i % 240 + 1))
        for n in (1, 2):
            codec.decode(0x200 + n, codec.encode_rpdo(0x0F, i % 1000 - 500))
            codec.decode(0x180 + n, codec.encode_tpdo(0x27, i * 7, i & 0xFFFF))

    nodes = {}
    net = canopen.Network()
    for n in (1, 2):
        node = canopen.LocalNode(n, load_od(n))
        net.add_node(node)
        node.rpdo.read(from_od=True)
        node.tpdo.read(from_od=True)
        nodes[n] = node

    def canopen_cycle(i: int = 0) -> None:
        bytes([i % 240 + 1])
        for node in nodes.values():
            rp = node.rpdo[1]
            rp["Controlword"].raw = 0x0F
            rp["Target torque"].raw = i % 1000 - 500
            data = bytes(rp.data)
            rp.data[:] = data
            (rp["Controlword"].raw, rp["Target torque"].raw)
            tp = node.tpdo[1]
            tp["Statusword"].raw = 0x27
            tp["Position actual value"].raw = i * 7
            tp["Sample time stamp"].raw = i & 0xFFFF
            data = bytes(tp.data)
            tp.data[:] = data
            (tp["Statusword"].raw, tp["Position actual value"].raw, tp["Sample time stamp"].raw)

    db = cantools.database.load_string(dbc_text(codec), "dbc")
    names = ("SYNC", "RPDO1_1", "RPDO1_2", "TPDO1_1", "TPDO1_2")
    msgs = {name: db.get_message_by_name(name) for name in names}

    def cantools_cycle(i: int = 0) -> None:
        msgs["SYNC"].decode(msgs["SYNC"].encode({"SyncCounter": i % 240 + 1}))
        for n in (1, 2):
            m = msgs[f"RPDO1_{n}"]
            m.decode(m.encode({f"Controlword_{n}": 0x0F, f"TargetTorque_{n}": i % 1000 - 500}))
            m = msgs[f"TPDO1_{n}"]
            m.decode(m.encode({f"Statusword_{n}": 0x27, f"PositionActual_{n}": i * 7 % 2**31,
                               f"SampleTimeUs_{n}": i & 0xFFFF}))

    return {"struct_codecs_us": _per_cycle_us(struct_cycle),
            "canopen_pdo_api_us": _per_cycle_us(canopen_cycle, 5000),
            "cantools_us": _per_cycle_us(cantools_cycle, 5000)}


def bench_ping_pong(rounds: int) -> dict:
    group, port = channel_for_run(f"bench-{uuid.uuid4()}")
    rtt = sorted(t / 1000.0 for t in measure_ping_pong(rounds, group, port))
    return {"rounds": rounds, "p50_us": rtt[len(rtt) // 2], "p99_us": rtt[int(len(rtt) * 0.99)],
            "min_us": rtt[0], "max_us": rtt[-1], "mean_us": sum(rtt) / len(rtt), "group": group, "port": port}


from report import emit  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5000)
    ap.add_argument("--json")
    args = ap.parse_args()
    report = {"cycle_codecs": bench_codecs(), "udp_multicast_ping_pong": bench_ping_pong(args.rounds)}
    emit(report, args.json)


if __name__ == "__main__":
    main()
