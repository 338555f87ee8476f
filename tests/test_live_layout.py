"""The Foxglove layout of docs/foxglove/ reads topics and fields that the run really has."""

from __future__ import annotations

import json

import pytest

from runlog import schemas
from tools.live_layout import OUT, PLOTS, SCRIPT, SCRIPT_FIELDS, SCRIPT_SCHEMA, SCRIPT_TOPIC, message_paths, split_path

# the topics each process registers (firmware_sim/firmware.py, plant_emulator/process.py) and their schemas
TOPICS = {"/firmware/cycle": schemas.FIRMWARE_CYCLE, "/controller/state": schemas.CONTROLLER_STATE,
          "/reference": schemas.REFERENCE, "/plant/truth": schemas.PLANT_TRUTH, "/can/frames": schemas.CAN_FRAME,
          "/robot/pose": schemas.FOXGLOVE_POSE_IN_FRAME, "/reference/pose": schemas.FOXGLOVE_POSE_IN_FRAME,
          "/tf": schemas.FOXGLOVE_FRAME_TRANSFORM, "/firmware/log": schemas.FOXGLOVE_LOG,
          "/plant/log": schemas.FOXGLOVE_LOG, SCRIPT_TOPIC: SCRIPT_SCHEMA}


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
    ys = {y for _, series in PLOTS.values() for _, y, _ in series}
    assert {"/controller/state.e[0]", "/controller/state.k[2]", "/controller/state.f_hat[0]",
            "/plant/truth.delta[0]", "/firmware/cycle.wake_latency_ns"} <= ys


def test_the_layout_file_is_the_generators_output():
    """docs/foxglove/wmr-hil.json is what ``python -m tools.live_layout`` writes (regenerate after edits)."""
    pytest.importorskip("foxglove", reason="the live extra: pip install -e '.[live]'")
    from tools.live_layout import build

    assert json.loads(OUT.read_text(encoding="utf-8")) == json.loads(build())


def test_the_user_script_reads_fields_of_the_cycle_topic():
    import re

    used = set(re.findall(r"\bm\.([a-z_]+)", SCRIPT))
    assert used == set(SCRIPT_FIELDS)
    assert set(SCRIPT_FIELDS) <= set(schemas.FIRMWARE_CYCLE["properties"])
    assert '"/firmware/cycle"' in SCRIPT and SCRIPT_TOPIC in SCRIPT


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
