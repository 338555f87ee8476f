"""Wire time of CAN frames and the bus load of a frame schedule (classic CAN).

Bit counts follow the Linux kernel's ``include/linux/can/length.h`` (``can_frame_bits``):
header (SOF, arbitration, control), data, CRC field (15 CRC + delimiter), footer (ACK slot,
ACK delimiter, EOF 7) and, by default, the 3-bit intermission. Worst-case stuffing adds one bit
per four over SOF…CRC delimiter, rounded down. An 8-byte standard frame is 111 bits, 135 with
worst-case stuffing; an 8-byte extended frame 131 / 160.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import NamedTuple

HEADER_SFF_BITS = 19   # SOF 1, ID 11, RTR 1, IDE 1, r0 1, DLC 4
HEADER_EFF_BITS = 39   # SOF 1, ID-A 11, SRR 1, IDE 1, ID-B 18, RTR 1, r1 1, r0 1, DLC 4
CRC_FIELD_BITS = 16    # CRC 15 + CRC delimiter 1
FOOTER_BITS = 9        # ACK slot 1, ACK delimiter 1, EOF 7
INTERMISSION_BITS = 3


def frame_bits(data_len: int, extended: bool = False, stuffing: bool = False,
               intermission: bool = True) -> int:
    """Bits a classic CAN data frame of ``data_len`` bytes occupies on the wire."""
    if not 0 <= data_len <= 8:
        raise ValueError(f"classic CAN carries 0..8 data bytes, not {data_len}")
    bits = (HEADER_EFF_BITS if extended else HEADER_SFF_BITS) + 8 * data_len + CRC_FIELD_BITS
    if stuffing:
        bits += bits // 4
    bits += FOOTER_BITS
    if intermission:
        bits += INTERMISSION_BITS
    return bits


def wire_time_s(data_len: int, bitrate: float, extended: bool = False, stuffing: bool = False) -> float:
    """Seconds the frame holds the bus at ``bitrate`` [bit/s] (intermission included)."""
    return frame_bits(data_len, extended, stuffing) / bitrate


class ScheduledFrame(NamedTuple):
    """A frame sent ``rate_hz`` times a second."""

    name: str
    data_len: int
    rate_hz: float
    extended: bool = False


def bus_load(schedule: Iterable[ScheduledFrame], bitrate: float, stuffing: bool = False) -> float:
    """Fraction of the bit rate the schedule occupies (1.0 = saturated)."""
    bits_per_s = sum(frame_bits(f.data_len, f.extended, stuffing) * f.rate_hz for f in schedule)
    return bits_per_s / bitrate


def cyclic_schedule(rate_hz: float, nodes: int = 2, rpdo_len: int = 4, tpdo_len: int = 8,
                    sync_len: int = 1) -> list[ScheduledFrame]:
    """The bench's cyclic traffic: one SYNC, one RPDO1 and one TPDO1 per drive per period."""
    frames = [ScheduledFrame("SYNC", sync_len, rate_hz)]
    for n in range(nodes):
        frames += [ScheduledFrame(f"RPDO1 node {n + 1}", rpdo_len, rate_hz),
                   ScheduledFrame(f"TPDO1 node {n + 1}", tpdo_len, rate_hz)]
    return frames


def stuff_bits_of(can_id: int, data: bytes, extended: bool = False) -> int:
    """Stuff bits actually inserted for this frame (SOF…CRC), computing the real CRC-15.

    A frame's real length lies between ``frame_bits(n)`` and ``frame_bits(n, stuffing=True)``.
    """
    bits: list[int] = [0]  # SOF (dominant)
    if extended:
        base, ext = (can_id >> 18) & 0x7FF, can_id & 0x3FFFF
        bits += [*_bits(base, 11), 1, 1, *_bits(ext, 18), 0, 0, 0]
    else:
        bits += [*_bits(can_id, 11), 0, 0, 0]
    bits += _bits(len(data), 4)
    for byte in data:
        bits += _bits(byte, 8)
    bits += _bits(_crc15(bits), 15)
    count, run, last = 0, 0, None
    for b in bits:
        if b == last:
            run += 1
        else:
            run, last = 1, b
        if run == 5:
            count += 1
            run, last = 1, 1 - b  # the stuff bit has the opposite level and starts a new run
    return count


def _bits(value: int, width: int) -> list[int]:
    return [(value >> (width - 1 - i)) & 1 for i in range(width)]


def _crc15(bits: list[int]) -> int:
    crc = 0
    for b in bits:
        nxt = b ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= 0x4599
    return crc
