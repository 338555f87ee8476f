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


def can_frame_record(can_id: int, data: bytes, direction: str, t_ns: int, kind: str, source: str,
                     kernel_rx_ns: int | None = None, held_ns: int | None = None) -> dict:
    """A CAN frame as ROS can_msgs/Frame (11-bit data frame) seen at ``t_ns`` [ns] by ``source``
    ("plant" or "firmware"), ``direction`` "rx"/"tx" from that process, ``kind`` the decoded type;
    ``kernel_rx_ns``: of a received frame, when it was queued in the process's socket (the kernel's
    receive time stamp on the process's monotonic clock), left out when unknown; ``held_ns``: how
    long the plant's wire held the frame by injection (latency, jitter, wire time): a received one
    before the plant took it, a sent one before it went out; left out for a frame it did not hold."""
    rec = {"header": {"stamp": stamp(t_ns), "frame_id": "can"}, "id": can_id, "is_rtr": False,
           "is_extended": False, "is_error": False, "dlc": len(data), "data": list(data),
           "direction": direction, "source": source, "kind": kind}
    if kernel_rx_ns is not None:   # never null (runlog.schemas._optional)
        rec["kernel_rx_ns"] = kernel_rx_ns
    if held_ns is not None:
        rec["held_ns"] = held_ns
    return rec


def kernel_rx_ns(timestamp: float, rt_offset_ns: int) -> int | None:
    """A python-can receive time stamp (CLOCK_REALTIME seconds: the kernel's where the transport has
    one) on the monotonic clock, ``rt_offset_ns`` = realtime − monotonic; None for no stamp (0)."""
    return int(timestamp * 1e9) - rt_offset_ns if timestamp else None


def stamped_frame_record(can_id: int, data: bytes, direction: str, t_ns: int, kind: str, source: str,
                         rx_stamp: float, rt_offset_ns: int, held_ns: int | None = None) -> dict:
    """:func:`can_frame_record` of a frame with its python-can receive time stamp ``rx_stamp`` [s]
    (0: none, e.g. a sent frame; realtime − monotonic ``rt_offset_ns``), for ``RunLog.write_later``:
    built when the log is encoded, off the cycle's path."""
    return can_frame_record(can_id, data, direction, t_ns, kind, source, kernel_rx_ns(rx_stamp, rt_offset_ns),
                            held_ns)
