"""The Foxglove layout of docs/foxglove/: the paper's Figs. 3–6 and the timing plots.

The panels read the topics both a live view (``--live``, ``wmr-hil replay``) and a recorded
``run.mcap`` carry, by the field names of runlog/schemas.py, so one layout serves both. Message
paths are Foxglove's (``/topic.field[index]``). ``python -m tools.live.layout`` writes the JSON.

The file is in the layout format that Foxglove Studio 1.x, Lichtblick and current Foxglove all
import (*Import from file*): ``configById`` (panel id → config), a react-mosaic ``layout`` tree, and
``userNodes`` (user scripts). foxglove-sdk's newer ``foxglove.layouts`` format is read by current
Foxglove alone, so it is not used. Only what Studio 1.48 already had is used: plot x axes are log
time ("receive time") or one message path ("custom"); the trajectory (Fig. 3) needs three series
against three different x paths, which a user script folds into one topic (``TRAJECTORY_SCRIPT``).
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

OUT = Path(__file__).resolve().parents[2] / "docs" / "foxglove" / "wmr-hil.json"

SCRIPT_TOPIC = "/foxglove_script/cycle_timing"
SCRIPT_FIELDS = ("tpdo_rx_ns", "sync_sent_ns")
"""The fields of /firmware/cycle the script reads (checked against the schema by the tests)."""
SCRIPT_SCHEMA = {"title": "cycle_timing", "type": "object", "properties": {
    "tpdo_response_us": {"type": "array", "items": {"type": "number"}, "minItems": 2}}}
"""What the script publishes (a Foxglove user script runs in the viewer, on live and recorded data alike)."""
SCRIPT = """// TPDO response of each drive in one cycle: its TPDO received − SYNC sent [µs] (NaN: no TPDO)
type Output = { tpdo_response_us: number[] };

export const inputs = ["/firmware/cycle"];
export const output = "@OUTPUT@";

export default function script(event: { message: any }): Output | undefined {
  const m = event.message;
  if (m.sync_sent_ns == null || !Array.isArray(m.tpdo_rx_ns)) {
    return undefined;
  }
  return {
    tpdo_response_us: m.tpdo_rx_ns.map((t: number | null) => (t == null ? NaN : (t - m.sync_sent_ns) / 1000)),
  };
}
""".replace("@OUTPUT@", SCRIPT_TOPIC)

TRAJECTORY_TOPIC = "/foxglove_script/trajectory"
TRAJECTORY_FIELDS = {"/reference": ("x", "y"), "/plant/truth": ("x", "y"), "/controller/state": ("pose",)}
"""The fields each input topic of the trajectory script is read by (checked against the schemas)."""
TRAJECTORY_SCHEMA = {"title": "trajectory", "type": "object", "properties": {
    k: {"type": "number"} for k in ("x", "reference_y", "truth_y", "odometry_y")}}
TRAJECTORY_SCRIPT = """// Fig. 3: every reference, plant-truth and odometry message as one point X [m], Y [m] of its own
// series. X is shared, the other series' Y are NaN (not drawn), so one XY plot with one x path
// (all Foxglove versions have that) draws the three trajectories.
type Output = { x: number; reference_y: number; truth_y: number; odometry_y: number };

export const inputs = ["/reference", "/plant/truth", "/controller/state"];
export const output = "@OUTPUT@";

export default function script(event: { topic: string; message: any }): Output | undefined {
  const m = event.message;
  const out = { x: NaN, reference_y: NaN, truth_y: NaN, odometry_y: NaN };
  if (event.topic === "/reference") {
    out.x = m.x;
    out.reference_y = m.y;
  } else if (event.topic === "/plant/truth") {
    out.x = m.x;
    out.truth_y = m.y;
  } else if (Array.isArray(m.pose)) {
    out.x = m.pose[0];
    out.odometry_y = m.pose[1];
  } else {
    return undefined;
  }
  return out;
}
""".replace("@OUTPUT@", TRAJECTORY_TOPIC)
SCRIPTS = {"cycle_timing": ("cycle timing", SCRIPT), "trajectory": ("trajectory (Fig. 3)", TRAJECTORY_SCRIPT)}
SCRIPT_SCHEMAS = {SCRIPT_TOPIC: SCRIPT_SCHEMA, TRAJECTORY_TOPIC: TRAJECTORY_SCHEMA}

# (title, [(label, y path)]): against log time, except fig3 (against TRAJECTORY_TOPIC.x)
PLOTS: dict[str, tuple[str, list[tuple[str, str]]]] = {
    "fig3": ("Fig. 3 trajectory: Y [m] against X [m]", [
        ("reference", TRAJECTORY_TOPIC + ".reference_y"),
        ("robot (plant truth)", TRAJECTORY_TOPIC + ".truth_y"),
        ("robot (firmware odometry)", TRAJECTORY_TOPIC + ".odometry_y")]),
    "fig4": ("Fig. 4 posture errors e1 [m], e2 [m], e3 [rad]", [
        ("e1", "/controller/state.e[0]"), ("e2", "/controller/state.e[1]"),
        ("e3", "/controller/state.e[2]")]),
    "fig5": ("Fig. 5 adaptive gains k1 k2 k3", [
        ("k1", "/controller/state.k[0]"), ("k2", "/controller/state.k[1]"),
        ("k3", "/controller/state.k[2]")]),
    "fig6": ("Fig. 6 observer F̂ against the true disturbance δ [N, N·m]", [
        ("δ1", "/plant/truth.delta[0]"), ("δ2", "/plant/truth.delta[1]"),   # first: drawn over the noisier F̂
        ("F̂1", "/controller/state.f_hat[0]"), ("F̂2", "/controller/state.f_hat[1]")]),
    "torque": ("Wheel torques: commanded, quantised, applied [N·m]", [
        ("τR", "/controller/state.tau[0]"), ("τR quantised", "/controller/state.tau_q[0]"),
        ("τL", "/controller/state.tau[1]"), ("τL quantised", "/controller/state.tau_q[1]"),
        ("τR applied", "/plant/truth.tau_applied[0]"), ("τL applied", "/plant/truth.tau_applied[1]")]),
    "wake": ("Cycle timing: wake latency and compute [ns]", [
        ("wake latency", "/firmware/cycle.wake_latency_ns"),
        ("compute", "/firmware/cycle.compute_ns")]),
    "tpdo": ("TPDO response after SYNC, per drive [µs] (user script)", [
        ("drive 1", SCRIPT_TOPIC + ".tpdo_response_us[0]"),
        ("drive 2", SCRIPT_TOPIC + ".tpdo_response_us[1]")]),
    "age": ("Sample age at RPDO, sample → actuation [µs]", [
        ("sample age", "/firmware/cycle.sample_age_us"),
        ("sample → actuation", "/plant/truth.actuation_latency_us")]),
    "bus": ("Bus load per window [%]", [("bus load", "/can/bus_load.load_percent")]),
}
XY_PLOTS = {"fig3": TRAJECTORY_TOPIC + ".x"}
LOG_TOPICS = ("/firmware/log", "/plant/log")
STATE_PATH = "/firmware/log.message"
"""The firmware logs every safety-state change as "OLD -> NEW[: why]"; a state-transitions panel shows them."""
THREE_D_TOPICS = ("/robot/pose", "/reference/pose", "/tf")
TITLE_KEY = "foxglovePanelTitle"
"""The config key of a panel's title (Studio 1.x, Lichtblick and Foxglove)."""


def message_paths() -> list[str]:
    """Every message path the layout reads."""
    out = [y for _, series in PLOTS.values() for _, y in series] + list(XY_PLOTS.values())
    return out + list(LOG_TOPICS) + list(THREE_D_TOPICS) + ["/firmware/cycle", STATE_PATH]


def split_path(path: str) -> tuple[str, list[str | int]]:
    """``/topic.a[1]`` → (``/topic``, ["a", 1]); the topic ends at the first ``.``."""
    topic, _, rest = path.partition(".")
    fields: list[str | int] = []
    for name, index in re.findall(r"([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]", rest):
        fields.append(name if name else int(index))
    return topic, fields


def _plot(key: str, title: str, series) -> dict:
    cfg = {"paths": [{"value": y, "enabled": True, "timestampMethod": "receiveTime", "label": label}
                     for label, y in series],
           "showLegend": True, "legendDisplay": "floating", "showPlotValuesInLegend": False,
           "showXAxisLabels": True, "showYAxisLabels": True, "isSynced": key not in XY_PLOTS,
           "xAxisVal": "timestamp", "sidebarDimension": 240, TITLE_KEY: title}
    if key in XY_PLOTS:
        cfg.update(xAxisVal="custom", xAxisPath={"value": XY_PLOTS[key], "enabled": True})
    return cfg


def _split(direction: str, *items):
    """A react-mosaic tree splitting ``items`` evenly along ``direction`` ("row" or "column")."""
    if len(items) == 1:
        return items[0]
    return {"direction": direction, "first": items[0], "second": _split(direction, *items[1:]),
            "splitPercentage": round(100 / len(items), 2)}


def build() -> str:
    """The layout's JSON (configById, a mosaic layout tree, user scripts)."""
    cfg: dict[str, dict] = {}

    def panel(kind: str, name: str, config: dict) -> str:
        pid = f"{kind}!{name}"
        cfg[pid] = config
        return pid

    p = {k: panel("Plot", k, _plot(k, t, s)) for k, (t, s) in PLOTS.items()}
    top_down = {"distance": 4.5, "perspective": False, "phi": 0, "thetaOffset": 0, "target": [0, 0, 0],
                "targetOffset": [0.35, 0.5, 0], "targetOrientation": [0, 0, 0, 1], "fovy": 45, "near": 0.5, "far": 5000}
    three_d = panel("3D", "poses", {TITLE_KEY: "Robot and reference pose (3D)", "followTf": "world",
                                    "followMode": "follow-none", "cameraState": top_down,
                                    "topics": {t: {"visible": True} for t in ("/robot/pose", "/reference/pose")}})
    states = panel("StateTransitions", "safety", {TITLE_KEY: "Safety state changes (firmware log)", "isSynced": True,
                   "paths": [{"value": STATE_PATH, "timestampMethod": "receiveTime", "label": "firmware"}]})
    logs = [panel("RosOut", t.strip("/").replace("/", "_"), {TITLE_KEY: f"Log {t}", "searchTerms": [],
                  "minLogLevel": 1, "topicToRender": t}) for t in LOG_TOPICS]
    cycle = panel("RawMessages", "cycle", {TITLE_KEY: "Last cycle", "topicPath": "/firmware/cycle",
                  "diffEnabled": False, "diffMethod": "custom", "diffTopicPath": "", "showFullMessageForDiff": False})
    paper = _split("row", _split("column", p["fig3"], three_d),
                   _split("column", p["fig4"], p["fig5"], p["fig6"]))
    timing = _split("row", _split("column", p["wake"], p["tpdo"], p["age"], p["bus"], p["torque"]),
                    _split("column", states, *logs, cycle))
    timing["splitPercentage"] = 62
    tabs = panel("Tab", "main", {"activeTabIdx": 0, "tabs": [{"title": "Paper Figs. 3-6", "layout": paper},
                                                            {"title": "Timing, torques, logs", "layout": timing}]})
    layout = {"configById": cfg, "globalVariables": {},
              "userNodes": {k: {"name": n, "sourceCode": src} for k, (n, src) in SCRIPTS.items()},
              "playbackConfig": {"speed": 1}, "layout": tabs}
    return json.dumps(layout, indent=1, ensure_ascii=False) + "\n"


if __name__ == "__main__":
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(build(), encoding="utf-8")
    print(f"wrote {OUT}", file=sys.stderr)
