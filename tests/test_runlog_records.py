"""The CAN-frame record: one builder for both processes, matching the CAN_FRAME schema."""

import pathlib

from runlog.records import can_frame_record
from runlog.schemas import CAN_FRAME

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_record_is_the_schemas_frame():
    r = can_frame_record(0x181, b"\x27\x06\x10", "rx", 3_000_000_123, "TPDO1", "firmware")
    assert set(r) == set(CAN_FRAME["properties"]) - {"kernel_rx_ns", "held_ns"}   # optional: absent when unknown
    assert r["header"] == {"stamp": {"sec": 3, "nsec": 123}, "frame_id": "can"}
    assert (r["id"], r["dlc"], r["data"], r["direction"], r["source"], r["kind"]) == (
        0x181, 3, [0x27, 0x06, 0x10], "rx", "firmware", "TPDO1")
    assert not (r["is_rtr"] or r["is_extended"] or r["is_error"])


def test_a_received_frame_carries_its_kernel_time_on_the_monotonic_clock():
    from runlog.records import kernel_rx_ns

    r = can_frame_record(0x181, b"\x01", "rx", 5_000, "TPDO1", "plant", kernel_rx_ns(1.5, 1_000_000_000), 700)
    assert r["kernel_rx_ns"] == 500_000_000 and set(r) == set(CAN_FRAME["properties"])
    assert r["held_ns"] == 700 and "held_ns" not in CAN_FRAME["required"]
    assert kernel_rx_ns(0.0, 123) is None   # no stamp: the field is left out, never null
    assert "kernel_rx_ns" not in CAN_FRAME["required"]


def test_neither_process_builds_its_own_copy():
    for path in ("plant_emulator/process.py", "firmware_sim/firmware.py", "firmware_sim/records.py"):
        assert '"is_rtr"' not in (ROOT / path).read_text(), path


def test_a_queued_frame_record_is_the_same_record_built_later():
    """``stamped_frame_record`` (what both processes queue with ``write_later``) converts the receive
    stamp [s since the epoch] to the monotonic clock itself: 1.5 s with realtime − monotonic 1 s is
    0.5 s; a frame with no stamp (0) has no kernel time."""
    from runlog.records import stamped_frame_record

    r = stamped_frame_record(0x181, b"\x01", "rx", 5_000, "TPDO1", "plant", 1.5, 1_000_000_000, 700)
    assert (r["kernel_rx_ns"], r["held_ns"], r["source"]) == (500_000_000, 700, "plant")
    sent = stamped_frame_record(0x201, b"\x02", "tx", 5_000, "RxPdo1", "firmware", 0.0, 123)
    assert "kernel_rx_ns" not in sent and "held_ns" not in sent
