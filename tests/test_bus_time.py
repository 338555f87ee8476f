"""Bus-time model against the Linux kernel's can/length.h figures."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from bus.bus_time import ScheduledFrame, bus_load, cyclic_schedule, frame_bits, stuff_bits_of, wire_time_s


def test_kernel_figures_standard_frame():
    # include/linux/can/length.h: 8-byte SFF is 111 bits, 135 with worst-case stuffing
    assert frame_bits(8) == 111
    assert frame_bits(8, stuffing=True) == 135


def test_kernel_figures_extended_frame():
    assert frame_bits(8, extended=True) == 131
    assert frame_bits(8, extended=True, stuffing=True) == 160


def test_small_frames_and_intermission():
    assert frame_bits(0) == 47
    assert frame_bits(0, intermission=False) == 44
    assert frame_bits(1) == 55  # SYNC with counter


def test_wire_time():
    assert wire_time_s(8, 1e6) == pytest.approx(111e-6)
    assert wire_time_s(8, 500e3, stuffing=True) == pytest.approx(270e-6)


def test_bench_schedule_load():
    # SYNC(1) + 2 × RPDO1(4) + 2 × TPDO1(8) at 1 kHz: 55 + 2·79 + 2·111 = 435 bits per ms
    assert bus_load(cyclic_schedule(1000.0), 1e6) == pytest.approx(0.435)
    assert bus_load(cyclic_schedule(1000.0), 500e3) == pytest.approx(0.870)
    assert bus_load(cyclic_schedule(500.0), 1e6, stuffing=True) == pytest.approx(0.2625)
    assert bus_load([ScheduledFrame("x", 8, 100.0, extended=True)], 1e6) == pytest.approx(0.0131)


def test_bad_length():
    with pytest.raises(ValueError):
        frame_bits(9)


@given(st.integers(0, 0x7FF), st.binary(max_size=8))
def test_real_stuffing_is_within_worst_case(can_id, data):
    n = stuff_bits_of(can_id, data)
    assert 0 <= n <= frame_bits(len(data), stuffing=True) - frame_bits(len(data))


def test_stuffing_of_an_all_zero_frame():
    # ID 0, DLC 0: SOF + 11 + RTR + IDE + r0 + DLC = 19 zero bits, CRC of zeros is 0: 34 zeros,
    # one stuff bit after every fifth → 6
    assert stuff_bits_of(0x000, b"") == 6
    # 0x7FF, DLC 8, 0xFF data: long runs of ones; never more than the worst case of 24
    assert 0 < stuff_bits_of(0x7FF, b"\xff" * 8) <= 24
