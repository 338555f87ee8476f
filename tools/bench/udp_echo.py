"""A CAN peer process for transport tests and benchmarks (over any ``bus.transport`` bus).

    python -m tools.bench.udp_echo echo   GROUP PORT COUNT   # answer each frame 0x100 with 0x101, same data
    python -m tools.bench.udp_echo stream GROUP PORT COUNT   # send COUNT frames 0x102 with a sequence number

Prints ``ready`` once its socket has joined the group, and ``done N`` at the end.
"""

from __future__ import annotations

import struct
import sys
import time

import can

from bus.transport import open_udp_multicast

REQUEST, REPLY, STREAM = 0x100, 0x101, 0x102


def echo(bus: can.BusABC, count: int, idle_timeout: float = 10.0) -> int:
    answered = 0
    while answered < count:
        msg = bus.recv(idle_timeout)
        if msg is None:
            break
        if msg.arbitration_id == REQUEST:
            bus.send(can.Message(arbitration_id=REPLY, data=msg.data, is_extended_id=False))
            answered += 1
    return answered


def stream(bus: can.BusABC, count: int) -> int:
    for seq in range(count):
        bus.send(can.Message(arbitration_id=STREAM, data=struct.pack("<I", seq), is_extended_id=False))
        if seq % 4 == 3:
            # the pace of a real 1 Mbit/s bus (≤ 9000 8-byte frames/s): UDP has no flow control, and
            # at this pace the default socket buffer covers ~20 ms of a descheduled receiver
            time.sleep(0.0004)
    return count


def round_trips_ns(bus: can.BusABC, count: int, timeout: float = 2.0) -> list[int]:
    """Send ``count`` requests to an ``echo`` peer; the round-trip time of each [ns]."""
    out = []
    clock = time.perf_counter_ns
    for seq in range(count):
        data = struct.pack("<I", seq)
        t0 = clock()
        bus.send(can.Message(arbitration_id=REQUEST, data=data, is_extended_id=False))
        while True:
            msg = bus.recv(timeout)
            if msg is None:
                raise TimeoutError(f"no reply to request {seq}")
            if msg.arbitration_id == REPLY and bytes(msg.data) == data:
                break
        out.append(clock() - t0)
    return out


def measure_ping_pong(count: int, group: str, port: int) -> list[int]:
    """Start an echo peer process on (group, port) and measure ``count`` round trips [ns]."""
    import subprocess

    peer = subprocess.Popen([sys.executable, "-m", "tools.bench.udp_echo", "echo", group, str(port), str(count)],
                            stdout=subprocess.PIPE, text=True)
    try:
        if peer.stdout.readline().strip() != "ready":
            raise RuntimeError("echo peer did not start")
        bus = open_udp_multicast(group, port)
        try:
            return round_trips_ns(bus, count)
        finally:
            bus.shutdown()
    finally:
        peer.wait(10)


def main(argv: list[str]) -> int:
    mode, group, port, count = argv[0], argv[1], int(argv[2]), int(argv[3])
    bus = open_udp_multicast(group, port)
    print("ready", flush=True)
    if mode == "stream":
        time.sleep(0.2)  # let the receiver start reading
    n = echo(bus, count) if mode == "echo" else stream(bus, count)
    print(f"done {n}", flush=True)
    bus.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
