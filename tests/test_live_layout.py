"""The Foxglove layout of docs/foxglove/ reads topics and fields that the run really has, in the
layout format and with the schemas that Foxglove Studio 1.x, Lichtblick and Foxglove can all read."""

from __future__ import annotations

import json

import pytest

from runlog import schemas
from runlog.live_tap import FRAME_COUNTS
from tools.live.layout import (
    OUT,
    PLOTS,
    SCRIPT,
    SCRIPT_FIELDS,
    SCRIPT_SCHEMAS,
    SCRIPT_TOPIC,
    SCRIPTS,
    TRAJECTORY_FIELDS,
    TRAJECTORY_SCRIPT,
    message_paths,
    split_path,
)

# the topics each process registers (firmware_sim/firmware.py, plant_emulator/process.py) and their schemas
TOPICS = {"/firmware/cycle": schemas.FIRMWARE_CYCLE, "/controller/state": schemas.CONTROLLER_STATE,
          "/reference": schemas.REFERENCE, "/plant/truth": schemas.PLANT_TRUTH, "/can/frames": schemas.CAN_FRAME,
          "/robot/pose": schemas.FOXGLOVE_POSE_IN_FRAME, "/reference/pose": schemas.FOXGLOVE_POSE_IN_FRAME,
          "/tf": schemas.FOXGLOVE_FRAME_TRANSFORM, "/firmware/log": schemas.FOXGLOVE_LOG,
          "/plant/log": schemas.FOXGLOVE_LOG, "/plant/injection": schemas.INJECTION, **SCRIPT_SCHEMAS}
try:  # the live view's own topic (tools/live/server.py imports foxglove-sdk lazily)
    from tools.live.server import BUS_LOAD, BUS_LOAD_TOPIC

    TOPICS[BUS_LOAD_TOPIC] = BUS_LOAD
except ImportError:  # pragma: no cover
    pass


def _resolve(schema: dict, fields: list) -> dict:
    node = schema
    for f in fields:
        if isinstance(f, int):
            assert node.get("type") == "array", f"index [{f}] into a non-array"
            assert f < node.get("minItems", 0), f"index [{f}] beyond the array's guaranteed length"
            node = node["items"]
        else:
            assert f in node.get("properties", {}), f"no field {f!r}"
            node = node["properties"][f]
    return node


@pytest.mark.parametrize("path", message_paths())
def test_every_layout_path_names_a_logged_field(path):
    topic, fields = split_path(path)
    assert topic in TOPICS, f"{topic} is not a topic of the run"
    leaf = _resolve(TOPICS[topic], fields)
    if fields and not path.endswith(".message"):  # plotted values are numbers (the state panel reads text)
        kinds = leaf.get("type")
        assert "number" in (kinds if isinstance(kinds, list) else [kinds]) or kinds == "integer", (path, kinds)


def test_the_papers_figures_are_there():
    ys = {y for _, series in PLOTS.values() for _, y in series}
    assert {"/controller/state.e[0]", "/controller/state.k[2]", "/controller/state.f_hat[0]",
            "/plant/truth.delta[0]", "/firmware/cycle.wake_latency_ns"} <= ys


def test_the_layout_file_is_the_generators_output():
    """docs/foxglove/wmr-hil.json is what ``python -m tools.live.layout`` writes (regenerate after edits)."""
    from tools.live.layout import build

    assert json.loads(OUT.read_text(encoding="utf-8")) == json.loads(build())


def test_the_user_script_reads_fields_of_the_cycle_topic():
    import re

    used = set(re.findall(r"\bm\.([a-z_]+)", SCRIPT))
    assert used == set(SCRIPT_FIELDS)
    assert set(SCRIPT_FIELDS) <= set(schemas.FIRMWARE_CYCLE["properties"])
    assert '"/firmware/cycle"' in SCRIPT and SCRIPT_TOPIC in SCRIPT


def test_the_trajectory_script_reads_fields_of_its_inputs():
    import re

    assert re.findall(r'inputs = \[(.*)\]', TRAJECTORY_SCRIPT)[0] == ", ".join(f'"{t}"' for t in TRAJECTORY_FIELDS)
    assert set(re.findall(r"\bm\.([a-z_]+)", TRAJECTORY_SCRIPT)) == {f for fs in TRAJECTORY_FIELDS.values() for f in fs}
    for topic, fields in TRAJECTORY_FIELDS.items():
        assert set(fields) <= set(TOPICS[topic]["properties"]), topic
    assert "pose" in TRAJECTORY_FIELDS["/controller/state"] and TOPICS["/controller/state"]["properties"]["pose"][
        "minItems"] >= 2   # it reads pose[0], pose[1]


def _foxglove_readable(schema: dict, where: str) -> None:
    """The rules of Foxglove's JSON-schema reader (parseJsonSchema in @foxglove/mcap-support, the same
    in Studio 1.48 and Lichtblick): an object's every property has one type name — boolean, string,
    number, integer, object (recursively) or array of one of those — or a oneOf of numeric consts."""
    assert schema.get("type") == "object", where
    for name, field in schema["properties"].items():
        at = f"{where}.{name}"
        if "oneOf" in field:
            assert all(isinstance(alt.get("const"), int | float) for alt in field["oneOf"]), at
            continue
        kind = field.get("type")
        assert kind in ("boolean", "string", "number", "integer", "object", "array"), (at, kind)
        if kind == "object":
            _foxglove_readable(field, at)
        elif kind == "array":
            item = field["items"].get("type")
            assert item in ("boolean", "string", "number", "integer", "object"), (at, item)
            if item == "object":
                _foxglove_readable(field["items"], at + "[]")
        if kind == "string" or (kind == "array" and field["items"].get("type") == "string"):
            assert field.get("contentEncoding", field.get("items", {}).get("contentEncoding")) in (None, "base64"), at


@pytest.mark.parametrize("name", sorted({s["title"] for s in [*TOPICS.values(), FRAME_COUNTS]}))
def test_every_schema_is_one_foxglove_can_read(name):
    """A topic whose schema Foxglove's reader rejects is dropped whole from the viewer (nullable
    ``"type": ["integer", "null"]`` did that to /plant/truth, /plant/injection and /firmware/cycle)."""
    schema = next(s for s in [*TOPICS.values(), FRAME_COUNTS] if s["title"] == name)
    _foxglove_readable(schema, name)


def test_the_layout_is_in_the_format_every_foxglove_imports():
    """configById + a mosaic tree of panel ids + userNodes; each script's output is a topic of the layout."""
    layout = json.loads(OUT.read_text(encoding="utf-8"))
    assert {"configById", "layout", "globalVariables", "userNodes", "playbackConfig"} <= set(layout)

    def ids(node):
        if isinstance(node, str):
            return [node]
        return ids(node["first"]) + ids(node["second"])

    root = ids(layout["layout"])
    assert root == ["Tab!main"]
    in_tabs = [i for tab in layout["configById"]["Tab!main"]["tabs"] for i in ids(tab["layout"])]
    assert sorted([*root, *in_tabs]) == sorted(layout["configById"])   # every panel placed once
    kinds = {i.split("!")[0] for i in layout["configById"]}
    assert kinds <= {"Tab", "Plot", "3D", "StateTransitions", "RosOut", "RawMessages"}   # all in Studio 1.48
    assert {n["sourceCode"] for n in layout["userNodes"].values()} == {src for _, src in SCRIPTS.values()}
    for plot in (c for i, c in layout["configById"].items() if i.startswith("Plot!")):
        assert plot["xAxisVal"] in ("timestamp", "custom")
        assert all(p["value"] in message_paths() for p in plot["paths"])


def test_live_without_the_extra_says_how_to_install(tmp_path):
    """``wmr-hil bench --live`` where foxglove-sdk cannot be imported: one line naming the install, exit 2."""
    import os
    import subprocess
    import sys

    fake = tmp_path / "foxglove"
    fake.mkdir()
    (fake / "__init__.py").write_text("raise ImportError('not installed')\n")
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    root = OUT.parent.parent.parent
    p = subprocess.run([sys.executable, "-m", "tools.cli", "bench", "--live", "--out", str(tmp_path / "o")], cwd=root,
                       env=env, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert p.stderr.strip() == "wmr-hil bench: the live view needs foxglove-sdk: pip install -e '.[live]'"
    assert not (tmp_path / "o").exists()   # refused before anything ran
