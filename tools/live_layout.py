"""The Foxglove layout of docs/foxglove/: the paper's Figs. 3–6 and the timing plots.

The panels read the topics both a live view (``--live``, ``wmr-hil replay``) and a recorded
``run.mcap`` carry, by the field names of runlog/schemas.py, so one layout serves both. Message
paths are Foxglove's (``/topic.field[index]``). ``python -m tools.live_layout`` writes the JSON
(foxglove-sdk's ``foxglove.layouts`` builds it, so its format is the app's own).

Plot x axes are log time ("receive time" in Foxglove), which live and recorded runs share; the
trajectory (Fig. 3) plots y against x.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

OUT = Path(__file__).resolve().parent.parent / "docs" / "foxglove" / "wmr-hil.json"

SCRIPT_TOPIC = "/foxglove_script/cycle_timing"
SCRIPT_FIELDS = ("tpdo_rx_ns", "sync_sent_ns")
"""The fields of /firmware/cycle the script reads (checked against the schema by the tests)."""
SCRIPT_SCHEMA = {"title": "cycle_timing", "type": "object", "properties": {
    "tpdo_response_us": {"type": "array", "items": {"type": "number"}, "minItems": 2}}}
"""What the script publishes (a Foxglove user script runs in the viewer, on live and recorded data alike)."""
SCRIPT = """// TPDO response of each drive in one cycle: its TPDO received − SYNC sent [µs] (null: no TPDO)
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
# (title, [(label, y path, x path or None)]): x path None = against time
PLOTS: dict[str, tuple[str, list[tuple[str, str, str | None]]]] = {
    "fig3": ("Fig. 3 trajectory: y [m] against x [m]", [
        ("reference", "/reference.y", "/reference.x"),
        ("robot (plant truth)", "/plant/truth.y", "/plant/truth.x"),
        ("robot (firmware odometry)", "/controller/state.pose[1]", "/controller/state.pose[0]")]),
    "fig4": ("Fig. 4 posture errors e1 [m], e2 [m], e3 [rad]", [
        ("e1", "/controller/state.e[0]", None), ("e2", "/controller/state.e[1]", None),
        ("e3", "/controller/state.e[2]", None)]),
    "fig5": ("Fig. 5 adaptive gains k1 k2 k3", [
        ("k1", "/controller/state.k[0]", None), ("k2", "/controller/state.k[1]", None),
        ("k3", "/controller/state.k[2]", None)]),
    "fig6": ("Fig. 6 observer F̂ against the true disturbance δ [N, N·m]", [
        ("F̂1", "/controller/state.f_hat[0]", None), ("δ1", "/plant/truth.delta[0]", None),
        ("F̂2", "/controller/state.f_hat[1]", None), ("δ2", "/plant/truth.delta[1]", None)]),
    "torque": ("Wheel torques: commanded, quantised, applied [N·m]", [
        ("τR", "/controller/state.tau[0]", None), ("τR quantised", "/controller/state.tau_q[0]", None),
        ("τL", "/controller/state.tau[1]", None), ("τL quantised", "/controller/state.tau_q[1]", None),
        ("τR applied", "/plant/truth.tau_applied[0]", None), ("τL applied", "/plant/truth.tau_applied[1]", None)]),
    "wake": ("Cycle timing: wake latency and compute [ns]", [
        ("wake latency", "/firmware/cycle.wake_latency_ns", None),
        ("compute", "/firmware/cycle.compute_ns", None)]),
    "tpdo": ("TPDO response after SYNC, per drive [µs] (user script)", [
        ("drive 1", SCRIPT_TOPIC + ".tpdo_response_us[0]", None),
        ("drive 2", SCRIPT_TOPIC + ".tpdo_response_us[1]", None)]),
    "age": ("Sample age at RPDO, sample → actuation [µs]", [
        ("sample age", "/firmware/cycle.sample_age_us", None),
        ("sample → actuation", "/plant/truth.actuation_latency_us", None)]),
}
LOG_TOPICS = ("/firmware/log", "/plant/log")
STATE_PATH = "/firmware/log.message"
"""The firmware logs every safety-state change as "OLD -> NEW[: why]"; a state-transitions panel shows them."""
THREE_D_TOPICS = ("/robot/pose", "/reference/pose", "/tf")


def message_paths() -> list[str]:
    """Every message path the layout reads."""
    out = []
    for _, series in PLOTS.values():
        for _, y, x in series:
            out += [y] + ([x] if x else [])
    return out + list(LOG_TOPICS) + list(THREE_D_TOPICS) + ["/firmware/cycle", STATE_PATH]


def split_path(path: str) -> tuple[str, list[str | int]]:
    """``/topic.a[1]`` → (``/topic``, ["a", 1]); the topic ends at the first ``.``."""
    topic, _, rest = path.partition(".")
    fields: list[str | int] = []
    for name, index in re.findall(r"([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]", rest):
        fields.append(name if name else int(index))
    return topic, fields


def _plot(fl, title: str, series, xy: bool):
    paths = [fl.PlotSeries(label=label, value=y, timestamp_method="receiveTime",
                           **({"x_value_path": x} if x else {})) for label, y, x in series]
    cfg = fl.PlotConfig(paths=paths, show_legend=True, legend_display="top",
                        **({"x_axis_val": "custom", "x_axis_path": fl.PlotXAxisPath(value=series[0][2])} if xy else {}))
    return fl.PlotPanel(title=title, config=cfg)


def build() -> str:
    """The layout's JSON (foxglove-sdk's layout format)."""
    import foxglove.layouts as fl

    p = {k: _plot(fl, t, s, k == "fig3") for k, (t, s) in PLOTS.items()}
    three_d = fl.ThreeDeePanel(title="Robot and reference pose (3D)", config=fl.ThreeDeeConfig(fixed_frame="world",
        topics={t: fl.BaseRendererPoseTopicSettings(visible=True)
        for t in ("/robot/pose", "/reference/pose")}))
    states = fl.StateTransitionsPanel(title="Safety state changes (firmware log)", config=fl.StateTransitionsConfig(
        paths=[fl.StateTransitionsSeries(value=STATE_PATH, label="firmware", timestamp_method="receiveTime")]))
    logs = fl.LogPanel(title="Safety state changes and logs", config=fl.LogConfig(min_log_level=1))
    cycle = fl.RawMessagesPanel(title="Last cycle", config=fl.RawMessagesConfig(topic_path="/firmware/cycle"))

    def col(*items, props=None):
        return fl.SplitContainer(direction="column", items=[
            fl.SplitItem(content=c, proportion=(props[i] if props else 1)) for i, c in enumerate(items)])

    def row(*items, props=None):
        return fl.SplitContainer(direction="row", items=[
            fl.SplitItem(content=c, proportion=(props[i] if props else 1)) for i, c in enumerate(items)])

    paper = row(col(p["fig3"], three_d), col(p["fig4"], p["fig5"], p["fig6"]), props=[1, 1])
    timing = row(col(p["wake"], p["tpdo"], p["age"], p["torque"]), col(states, logs, cycle), props=[2, 1])
    layout = fl.Layout(user_scripts={"cycle_timing": fl.UserScript(name="cycle timing", source_code=SCRIPT)},
                       content=fl.TabContainer(tabs=[fl.TabItem(title="Paper Figs. 3-6", content=paper),
                                                     fl.TabItem(title="Timing, torques, logs", content=timing)]))
    return json.dumps(json.loads(layout.to_json()), indent=1, ensure_ascii=False) + "\n"


if __name__ == "__main__":
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(build(), encoding="utf-8")
    print(f"wrote {OUT}", file=sys.stderr)
