"""JSON Schemas of the run's topics (units in the descriptions), Foxglove well-known schemas."""

from __future__ import annotations

_TIME = {"type": "object", "title": "time", "properties": {
    "sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}
_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}


def _obj(title: str, description: str, props: dict, required: list[str] | None = None) -> dict:
    """An object schema; every property is required but those made with :func:`_optional`."""
    if required is None:
        required = [k for k, v in props.items() if not v.get("description", "").endswith(ABSENT)]
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title,
            "description": description, "type": "object", "properties": props, "required": required}


def _num(desc: str) -> dict:
    return {"type": "number", "description": desc}


def _int(desc: str) -> dict:
    return {"type": "integer", "description": desc}


ABSENT = "(absent when unknown)"


def _optional(kind: str, desc: str = "") -> dict:
    """A property left out of the message when its value is unknown (not required; never null, so a
    strict JSON Schema reader accepts every message). One type name: Foxglove's and Lichtblick's
    JSON-schema readers take one per field and reject the whole topic for ``[kind, "null"]``."""
    return {"type": kind, "description": (desc + " " if desc else "") + ABSENT}


def _nullable(kind: str, desc: str = "") -> dict:
    """An array item that may be null (a drive that did not answer), said in the description for the
    reason of :func:`_optional`; a strict reader takes such an array's nulls as invalid."""
    return {"type": kind, "description": (desc + " " if desc else "") + "(null when absent)"}


def _arr(desc: str, n: int) -> dict:
    return {"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n, "description": desc}


CAN_FRAME = _obj("can_msgs/Frame", "A CAN frame as ROS can_msgs/Frame, plus where it was seen", {
    "header": {"type": "object", "properties": {"stamp": _TIME, "frame_id": {"type": "string"}}},
    "id": _int("arbitration id"),
    "is_rtr": {"type": "boolean"}, "is_extended": {"type": "boolean"}, "is_error": {"type": "boolean"},
    "dlc": _int("data length code"),
    "data": {"type": "array", "items": {"type": "integer", "minimum": 0, "maximum": 255}, "maxItems": 8},
    "direction": {"type": "string", "enum": ["rx", "tx"], "description": "as seen by the logging process"},
    "source": {"type": "string", "description": "logging process: plant or firmware"},
    "kind": {"type": "string", "description": "decoded frame type, or the decode error"},
    "kernel_rx_ns": _optional("integer", "received frames: the kernel's receive time stamp (SO_TIMESTAMPNS, "
                                         "socketcan's), on the logging process's monotonic clock [ns]"),
    "held_ns": _optional("integer", "plant: how long its wire held the frame by injection (latency, jitter, "
                                    "wire time): a received one before the plant took it, a sent one before "
                                    "it went out [ns]"),
})

PLANT_TRUTH = _obj("wmr_hil/PlantTruth", "Ground truth at a SYNC (SI units)", {
    "t": _num("plant time since the first SYNC [s]"),
    "sync_counter": _optional("integer", "the SYNC's counter"),
    "x": _num("X [m]"), "y": _num("Y [m]"), "theta": _num("θ [rad], unwrapped"),
    "v": _num("v [m/s]"), "omega": _num("ω [rad/s]"),
    "delta": _arr("disturbance δ(t) [N, N·m]", 2),
    "tau_cmd": _arr("wheel torque set-points (R, L) from the drives [N·m]", 2),
    "tau_applied": _arr("wheel torques delivered after lag and friction (R, L) [N·m]", 2),
    "target_permille": _arr("target torque 0x6071 each drive last received (R, L) [‰ of rated]; a drive "
                            "applies it only in OPERATION ENABLED", 2),
    "counts": _arr("latched encoder counts (R, L)", 2),
    "motor_current_a": _arr("motor currents (R, L) [A] = motor torque / K_t", 2),
    "copper_loss_w": _num("i² R of both windings [W]"),
    "wheel_angle": _arr("true wheel angles (R, L) [rad]", 2),
    "sample_time_ns": _int("monotonic time of the encoder latch [ns]"),
    "sync_arrival_ns": _int("monotonic time the SYNC arrived (kernel receive time stamp where the "
                            "transport has one) [ns]"),
    "actuation_latency_us": _optional("number", "from the sample the applied torque was computed from to "
                                                          "its application [µs]"),
    "drive_states": {"type": "array", "items": {"type": "string"}},
})

INJECTION = _obj("wmr_hil/Injection", "A fault or effect the plant injected", {
    "kind": {"type": "string"}, "can_id": _optional("integer", "the frame's id"), "detail": {"type": "string"},
    "t": _num("plant time [s]"),
})

FIRMWARE_CYCLE = _obj("wmr_hil/FirmwareCycle", "Timing of one control cycle (monotonic ns)", {
    "cycle": _int("cycle index"), "deadline_ns": _int("scheduled wake"), "wake_ns": _int("actual wake"),
    "sync_sent_ns": _int(""), "tpdo_rx_ns": {"type": "array", "items": _nullable("integer")},
    "tpdo_stamp_us": {"type": "array", "items": _nullable("integer"),
                      "description": "sample time stamp 0x2001 of each drive's TPDO used (µs, mod 2^16)"},
    "rpdo_sent_ns": _int(""), "compute_ns": _int("estimate + control + quantise"),
    "wake_latency_ns": _int("wake − deadline"), "miss": {"type": "boolean"},
    "missing_tpdo": {"type": "array", "items": {"type": "integer"}},
    "sample_age_us": _optional("number", "RPDO sent − drive's latch time [µs]"),
    "late_tpdo": {"type": "array", "items": {"type": "object", "properties": {
        "node": _int("drive node id"), "rx_ns": _int("read by the firmware (monotonic) [ns]"),
        "kernel_rx_ns": _optional("integer", "in the firmware's socket (kernel receive time stamp, monotonic) [ns]"),
        "stamp_us": _optional("integer", "its sample time stamp 0x2001 (µs, mod 2^16)")},
        "required": ["node", "rx_ns"]},
        "description": "the TPDOs this cycle's supervision judged late (answers to earlier SYNCs); a drive in "
                       "it and in missing_tpdo had late answers only " + ABSENT},
})

FIRMWARE_GAP = _obj("wmr_hil/FirmwareGap", "Cycles one drive's samples were predicted through", {
    "t_ns": _int("SYNC time of the gap's first cycle (monotonic ns)"), "node": _int("drive node id"),
    "length_us": _int("last sample's SYNC to the gap's last SYNC [µs]"),
    "cycles_predicted": _int("cycles predicted through"),
    "cause": {"type": "string", "enum": ["missing", "stale", "late"]},
})

CONTROLLER_STATE = _obj("wmr_hil/ControllerState", "Controller quantities of one cycle (SI units)", {
    "t": _num("trajectory time [s]"),
    "e": _arr("posture error (e1 [m], e2 [m], e3 [rad]) seen by the controller", 3),
    "k": _arr("gains k1, k2, k3", 3), "v_c": _arr("virtual velocity (v_c, ω_c)", 2),
    "eta": _arr("η = V − V_c", 2), "f_hat": _arr("observer estimate F̂ [N, N·m]", 2),
    "velocity": _arr("estimated (v, ω)", 2), "pose": _arr("odometry (X, Y, θ)", 3),
    "tau": _arr("wheel torques before quantisation (R, L) [N·m]", 2),
    "tau_q": _arr("wheel torques after quantisation (R, L) [N·m]", 2),
    "torque_permille": _arr("target torque sent (R, L) [‰ of rated]", 2),
})

REFERENCE = _obj("wmr_hil/Reference", "Reference at a cycle (SI units)", {
    "t": _num("[s]"), "x": _num("[m]"), "y": _num("[m]"), "theta": _num("[rad]"),
    "v": _num("[m/s]"), "omega": _num("[rad/s]")})

JUDGE_ERROR = _obj("wmr_hil/JudgeError", "The plant-side judge's tracking error as the run goes (SI units)", {
    "t": _num("trajectory time since time zero [s]"),
    "e": _arr("posture error (e1 [m], e2 [m], e3 [rad]) of plant truth against the reference", 3),
    "norm": _num("|e| = sqrt(e1² + e2² + e3²)")})

FOXGLOVE_LOG = _obj("foxglove.Log", "A log message", {
    "timestamp": _TIME, "level": {"type": "integer", "enum": [0, 1, 2, 3, 4, 5],
                                  "description": "0 unknown, 1 debug, 2 info, 3 warning, 4 error, 5 fatal"},
    "message": {"type": "string"}, "name": {"type": "string"}, "file": {"type": "string"},
    "line": {"type": "integer", "minimum": 0}})

FOXGLOVE_POSE_IN_FRAME = _obj("foxglove.PoseInFrame", "A timestamped pose in a named frame", {
    "timestamp": _TIME, "frame_id": {"type": "string"},
    "pose": {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}}})

FOXGLOVE_FRAME_TRANSFORM = _obj("foxglove.FrameTransform", "A transform between two frames", {
    "timestamp": _TIME, "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
    "translation": _VEC3, "rotation": _QUAT})

LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
