"""A CANopen master written with the canopen package, for testing the plant's drives (and only
them: it shares nothing with firmware_sim). It starts the plant as a real OS process."""

from __future__ import annotations

import threading
import time
import uuid
from pathlib import Path

import canopen

from bus.object_dictionary import load_od
from bus.transport import channel_for_run, open_udp_multicast
from tools.bench.launch import start_plant, stop, summary_of

ROOT = Path(__file__).resolve().parent.parent


class PlantUnderTest:
    """``wmr-hil plant`` in its own process on a private multicast channel."""

    def __init__(self, tmp: Path, *overrides: str, mode: str = "lockstep") -> None:
        self.run_id = f"plant-test-{uuid.uuid4()}"
        self.group, self.port = channel_for_run(self.run_id)
        self.part = tmp / f"{self.run_id}.mcap"
        sets = [a for o in overrides for a in ("--set", o)]
        self.listener = open_udp_multicast(self.group, self.port)  # joins before the plant boots
        self.proc = start_plant(["--run-id", self.run_id, "--transport", "udp_multicast", "--mode", mode,
                                 "--out", str(self.part), "--max-wall", "120", *sets])

    def stop(self) -> dict:
        out, err = stop(self.proc, 20)
        self.listener.shutdown()
        assert self.proc.returncode == 0, err
        summary = summary_of(out)
        assert summary is not None, f"no summary in {out!r}"
        return summary


class Master:
    """canopen Network + two RemoteNodes; SYNC/RPDO/TPDO through canopen's own objects."""

    def __init__(self, plant: PlantUnderTest, nodes=(1, 2)) -> None:
        self.bus = open_udp_multicast(plant.group, plant.port)
        self.net = canopen.Network(self.bus)
        self.net.connect()  # bus given: only starts canopen's Notifier
        self.nodes = {}
        self.tpdos: dict[int, list[tuple[float, int, int, int]]] = {n: [] for n in nodes}
        self.emcy: list[tuple[int, int]] = []
        self._got = threading.Condition()
        for n in nodes:
            node = canopen.RemoteNode(n, load_od(n))
            self.net.add_node(node)
            node.sdo.RESPONSE_TIMEOUT = 2.0
            node.tpdo.read(from_od=True)
            node.rpdo.read(from_od=True)
            node.tpdo[1].add_callback(self._on_tpdo)
            node.emcy.add_callback(lambda e, n=n: self.emcy.append((n, e.code)))
            self.nodes[n] = node
        self.counter = 0

    def _on_tpdo(self, pdo) -> None:
        node = int(pdo.cob_id) - 0x180
        with self._got:
            self.tpdos[node].append((time.monotonic(), pdo["Statusword"].raw, pdo["Position actual value"].raw,
                                     pdo["Sample time stamp"].raw))
            self._got.notify_all()

    def nmt_start(self) -> None:
        self.net.nmt.send_command(0x01)  # broadcast: start all

    def sync(self, wait: bool = True, timeout: float = 1.0) -> None:
        """One SYNC with counter; with ``wait``, until both drives' TPDOs for it have arrived."""
        before = {n: len(v) for n, v in self.tpdos.items()}
        self.counter = self.counter % 240 + 1
        self.net.sync.transmit(self.counter)
        if not wait:
            return
        deadline = time.monotonic() + timeout
        with self._got:
            while any(len(self.tpdos[n]) <= before[n] for n in self.tpdos):
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"no TPDO after SYNC {self.counter}: {self.last()}")
                self._got.wait(left)

    def rpdo(self, node: int, controlword: int, torque: int) -> None:
        pdo = self.nodes[node].rpdo[1]
        pdo["Controlword"].raw = controlword
        pdo["Target torque"].raw = torque
        pdo.transmit()

    def cycle(self, controlword: int, torques=(0, 0), wait: bool = True) -> None:
        """RPDOs for the next SYNC, then the SYNC."""
        for n, t in zip(self.nodes, torques):
            self.rpdo(n, controlword, t)
        self.sync(wait)

    def last(self) -> dict[int, tuple | None]:
        return {n: (v[-1] if v else None) for n, v in self.tpdos.items()}

    def statusword(self, node: int) -> int:
        return self.tpdos[node][-1][1]

    def close(self) -> None:
        self.net.disconnect()


def enable(master: Master, torques=(0, 0), sync_window_us: int | None = 1_000_000) -> None:
    """NMT start, mode 10 (and the SYNC watchdog window, so that a test may pause) over SDO,
    then shutdown → switch on → enable operation in cyclic RPDOs."""
    for node in master.nodes.values():
        node.sdo[0x6060].raw = 10
        if sync_window_us is not None:
            node.sdo[0x2003].raw = sync_window_us
    master.nmt_start()
    time.sleep(0.05)
    for cw in (0x06, 0x07, 0x0F):
        master.cycle(cw, torques)
