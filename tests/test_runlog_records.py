"""The CAN-frame record: one builder for both processes, matching the CAN_FRAME schema."""

import pathlib

from runlog.records import can_frame_record
from runlog.schemas import CAN_FRAME

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_record_is_the_schemas_frame():
    r = can_frame_record(0x181, b"\x27\x06\x10", "rx", 3_000_000_123, "TPDO1", "firmware")
    assert set(r) == set(CAN_FRAME["properties"])
    assert r["header"] == {"stamp": {"sec": 3, "nsec": 123}, "frame_id": "can"}
    assert (r["id"], r["dlc"], r["data"], r["direction"], r["source"], r["kind"]) == (
        0x181, 3, [0x27, 0x06, 0x10], "rx", "firmware", "TPDO1")
    assert not (r["is_rtr"] or r["is_extended"] or r["is_error"])


def test_neither_process_builds_its_own_copy():
    for path in ("plant_emulator/process.py", "firmware_sim/firmware.py", "firmware_sim/records.py"):
        assert '"is_rtr"' not in (ROOT / path).read_text(), path
