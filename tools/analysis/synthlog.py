"""Synthetic CiA 402 bus traffic with known truth (SYNC jitter, TPDO responses, missing and late
TPDOs, a bad stretch), written as candump ``-L``, ASC or BLF — for the analysis tests and the
benchmarks, which need logs whose right answer is known without the code under test.

Every time stamp is a whole microsecond, so candump's and ASC's 6-decimal text is exact.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Bad:
    """Cycles [first, last) with a larger SYNC jitter and some TPDOs missing or late."""
    first: int
    last: int
    sync_jitter_us: int = 600
    missing_every: int = 7        # every 7th cycle of the stretch: node 1's TPDO missing
    late_every: int = 5           # every 5th: node 2's TPDO answers 0.75 period late


@dataclass
class Bus:
    """Frames in time order (µs time stamps) and the truth they were made from."""
    t_us: np.ndarray
    can_id: np.ndarray
    dlc: np.ndarray
    sync_us: np.ndarray                  # SYNC times
    response_us: dict[int, np.ndarray]   # per node: TPDO time − its SYNC's time, for the TPDOs sent
    missing: int                         # TPDOs not sent
    late: int                            # TPDOs sent later than 0.6 period
    iface: str = "can0"


def cia402_bus(cycles: int, period_us: int = 2000, nodes: tuple[int, ...] = (1, 2), sync_jitter_us: int = 40,
               response_us: tuple[int, ...] = (150, 300), response_jitter_us: int = 30, rpdo_after_us: int = 900,
               seed: int = 1, bad: Bad | None = None, start_us: int = 1_000_000_000, iface: str = "can0",
               emcy_at: tuple[int, ...] = ()) -> Bus:
    """SYNC (0x080) every ``period_us`` + U{0..sync_jitter_us}; TPDO1 of each node at SYNC +
    ``response_us[i]`` + U{0..response_jitter_us}; RPDO1 of each node at SYNC + ``rpdo_after_us``;
    EMCY of node 1 at the SYNCs of ``emcy_at`` (cycle numbers) + 50 µs."""
    rng = np.random.default_rng(seed)
    k = np.arange(cycles)
    jit = rng.integers(0, sync_jitter_us + 1, cycles)
    in_bad = np.zeros(cycles, bool)
    if bad is not None:
        in_bad[bad.first:bad.last] = True
        jit[in_bad] = rng.integers(0, bad.sync_jitter_us + 1, int(in_bad.sum()))
    sync = start_us + k * period_us + jit
    parts_t, parts_id, parts_dlc = [sync], [np.full(cycles, 0x080)], [np.ones(cycles, np.int64)]
    response, missing, late = {}, 0, 0
    rel = k - (bad.first if bad is not None else 0)
    for i, node in enumerate(nodes):
        r = response_us[i] + rng.integers(0, response_jitter_us + 1, cycles)
        send = np.ones(cycles, bool)
        if bad is not None and i == 0:
            send &= ~(in_bad & (rel % bad.missing_every == 0))
        if bad is not None and i == 1:
            lt = in_bad & (rel % bad.late_every == 1)
            r = np.where(lt, int(0.75 * period_us), r)
        missing += int((~send).sum())
        late += int((send & (r > 0.6 * period_us)).sum())
        response[node] = r[send]
        parts_t += [sync[send] + r[send], sync + rpdo_after_us]
        parts_id += [np.full(int(send.sum()), 0x180 + node), np.full(cycles, 0x200 + node)]
        parts_dlc += [np.full(int(send.sum()), 8), np.full(cycles, 4)]
    if emcy_at:
        e = np.asarray(emcy_at)
        parts_t.append(sync[e] + 50)
        parts_id.append(np.full(len(e), 0x081))
        parts_dlc.append(np.full(len(e), 8))
    t = np.concatenate(parts_t)
    order = np.argsort(t, kind="stable")
    return Bus(t[order], np.concatenate(parts_id)[order], np.concatenate(parts_dlc)[order], sync, response,
               missing, late, iface)


def _payload(can_id: int, dlc: int) -> str:
    if can_id == 0x081:
        return "1023010000000000"   # EMCY 0x2310 (current), error register 0x01
    return "00" * dlc


def candump_lines(buses: list[Bus]) -> list[str]:
    """candump -L lines of one or several interfaces, merged in time order."""
    t = np.concatenate([b.t_us for b in buses])
    ids = np.concatenate([b.can_id for b in buses])
    dlc = np.concatenate([b.dlc for b in buses])
    iface = np.concatenate([np.full(len(b.t_us), i) for i, b in enumerate(buses)])
    order = np.argsort(t, kind="stable")
    names = [b.iface for b in buses]
    pay = {}
    out = []
    for ti, ci, di, ii in zip(t[order].tolist(), ids[order].tolist(), dlc[order].tolist(), iface[order].tolist()):
        key = (ci, di)
        p = pay.get(key)
        if p is None:
            p = pay[key] = f"{ci:03X}#{_payload(ci, di)}"
        out.append(f"({ti // 1_000_000}.{ti % 1_000_000:06d}) {names[ii]} {p}\n")
    return out


def write_candump(path: str | Path, buses: list[Bus]) -> Path:
    with open(path, "w") as fh:
        fh.writelines(candump_lines(buses))
    return Path(path)


def write_python_can(path: str | Path, bus: Bus) -> Path:
    """ASC, BLF, TRC (2.1) or candump -L (by suffix) through python-can's writers."""
    import can

    cls = {".asc": can.ASCWriter, ".blf": can.BLFWriter, ".log": can.CanutilsLogWriter,
           ".trc": can.TRCWriter}[Path(path).suffix]
    w = cls(str(path), channel=1) if cls is not can.CanutilsLogWriter else cls(str(path), channel=bus.iface)
    try:
        for ti, ci, di in zip(bus.t_us.tolist(), bus.can_id.tolist(), bus.dlc.tolist()):
            w.on_message_received(can.Message(timestamp=ti * 1e-6, arbitration_id=ci, is_extended_id=False,
                                              data=bytes.fromhex(_payload(ci, di)), channel=1))
    finally:
        w.stop()
    return Path(path)
