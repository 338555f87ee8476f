"""Records more than one process logs: the CAN frame of ``runlog.schemas.CAN_FRAME``, Foxglove poses."""

from __future__ import annotations

import math

from runlog.writer import stamp


def _quat(yaw: float) -> dict:
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}


def pose_msg(now: int, px: float, py: float, yaw: float) -> dict:
    """``foxglove.PoseInFrame`` in the world frame at ``now`` [ns]: (px, py) [m], yaw [rad]."""
    return {"timestamp": stamp(now), "frame_id": "world",
            "pose": {"position": {"x": px, "y": py, "z": 0.0}, "orientation": _quat(yaw)}}


def tf_msg(now: int, px: float, py: float, yaw: float) -> dict:
    """``foxglove.FrameTransform`` world → robot_estimate at ``now`` [ns]."""
    return {"timestamp": stamp(now), "parent_frame_id": "world", "child_frame_id": "robot_estimate",
            "translation": {"x": px, "y": py, "z": 0.0}, "rotation": _quat(yaw)}


def can_frame_record(can_id: int, data: bytes, direction: str, t_ns: int, kind: str, source: str) -> dict:
    """A CAN frame as ROS can_msgs/Frame (11-bit data frame) seen at ``t_ns`` [ns] by ``source``
    ("plant" or "firmware"), ``direction`` "rx"/"tx" from that process, ``kind`` the decoded type."""
    return {"header": {"stamp": stamp(t_ns), "frame_id": "can"}, "id": can_id, "is_rtr": False,
            "is_extended": False, "is_error": False, "dlc": len(data), "data": list(data),
            "direction": direction, "source": source, "kind": kind}
