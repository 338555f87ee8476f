"""The judge as the run goes, for the live view of a device-under-test run.

The plant's live tap forwards its ``/plant/truth`` (decimated, about 50 Hz); from each record after
time zero (every drive in OPERATION ENABLED, as :mod:`tools.judge.plant_view` defines it) this
publishes what the built-in firmware's own taps would have shown and a foreign master does not:
the reference at the same trajectory time (``/reference``, ``/reference/pose``) and the judge's
posture error (``/judge/error``). The verdict stays :class:`~tools.judge.plant_view.PlantJudge`'s,
on the whole record after the run.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable

from controller.posture import posture_error
from controller.reference_config import build_reference
from runlog.records import pose_msg
from runlog.schemas import FOXGLOVE_POSE_IN_FRAME, JUDGE_ERROR, REFERENCE
from tools.judge.plant_view import OPERATION_ENABLED
from tools.scenario import Scenario

Publish = Callable[[str, str, bytes, int, bytes], None]   # topic, schema name, schema JSON, log ns, data
_SCHEMAS = {name: (schema["title"], json.dumps(schema).encode())
            for name, schema in (("error", JUDGE_ERROR), ("ref", REFERENCE), ("pose", FOXGLOVE_POSE_IN_FRAME))}


class LiveJudge:
    """A listener of the live receiver: ``(topic, log_ns, data)`` of each message it passes on."""

    def __init__(self, scenario: Scenario, publish: Publish) -> None:
        self.traj = build_reference(scenario.reference)
        self.publish = publish
        self.t_zero: float | None = None
        self.published = 0
        self.malformed = 0

    def __call__(self, topic: str, log_ns: int, data: bytes) -> None:
        if topic != "/plant/truth":
            return
        try:
            r = json.loads(data)
            states, t, x, y, th = r["drive_states"], float(r["t"]), float(r["x"]), float(r["y"]), float(r["theta"])
        except (ValueError, KeyError, TypeError):
            self.malformed += 1
            return
        if self.t_zero is None:
            if not states or not all(s == OPERATION_ENABLED for s in states):
                return
            self.t_zero = t
        tau = t - self.t_zero
        ref = self.traj.sample(tau)
        e = posture_error(ref.x, ref.y, ref.theta, x, y, th)
        self._out("/judge/error", "error", log_ns, {"t": tau, "e": list(e), "norm": math.sqrt(sum(v * v for v in e))})
        self._out("/reference", "ref", log_ns, {"t": tau, "x": ref.x, "y": ref.y, "theta": ref.theta, "v": ref.v,
                                                  "omega": ref.omega})
        self._out("/reference/pose", "pose", log_ns, pose_msg(log_ns, ref.x, ref.y, ref.theta))

    def _out(self, topic: str, schema: str, log_ns: int, msg: dict) -> None:
        name, schema_json = _SCHEMAS[schema]
        self.publish(topic, name, schema_json, log_ns, json.dumps(msg).encode())
        self.published += 1
