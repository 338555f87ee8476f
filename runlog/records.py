"""Records that both processes log: the CAN frame of ``runlog.schemas.CAN_FRAME``."""

from __future__ import annotations

from runlog.writer import stamp


def can_frame_record(can_id: int, data: bytes, direction: str, t_ns: int, kind: str, source: str) -> dict:
    """A CAN frame as ROS can_msgs/Frame (11-bit data frame) seen at ``t_ns`` [ns] by ``source``
    ("plant" or "firmware"), ``direction`` "rx"/"tx" from that process, ``kind`` the decoded type."""
    return {"header": {"stamp": stamp(t_ns), "frame_id": "can"}, "id": can_id, "is_rtr": False,
            "is_extended": False, "is_error": False, "dlc": len(data), "data": list(data),
            "direction": direction, "source": source, "kind": kind}
