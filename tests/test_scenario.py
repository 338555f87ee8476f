"""Scenario files: the shipped paper scenario, validation errors naming the field."""

from pathlib import Path

import pytest

from tools.scenario import Scenario, ScenarioError, load_scenario, scenario_from_dict

ROOT = Path(__file__).resolve().parent.parent


def test_paper_toml_equals_embedded_default():
    sc = load_scenario(ROOT / "scenarios" / "paper.toml")
    default = Scenario()
    assert sc.reference == default.reference
    assert sc.robot == default.robot
    assert sc.initial == default.initial
    assert sc.model == default.model
    assert sc.controller == default.controller
    assert sc.simulation == default.simulation
    assert sc.disturbance == default.disturbance


def test_paper_numbers_are_the_defaults():
    c = Scenario().controller
    assert c.k_initial == (5, 5, 5) and c.k4 == 5 and c.k5 == 5
    assert c.learning_rates == (20, 1, 1) and c.activation_a == 1
    assert c.observer_gain == (50, 50)
    s = Scenario()
    assert (s.robot.mass, s.robot.inertia, s.robot.wheel_radius, s.robot.half_track) == (1, 2, 0.1, 0.3)
    assert s.initial.pose == (1.2, -1, 0) and s.simulation.duration == 20


@pytest.mark.parametrize("data, message", [
    ({"controller": {"k4": -1.0}}, r"controller.k4 = -1.0 is outside the allowed range \[0.0, 10000.0\]"),
    ({"controller": {"gain_sign": "up"}}, "controller.gain_sign = 'up' must be one of printed, gradient"),
    ({"controller": {"adaptive": 1}}, "controller.adaptive = 1 must be true or false"),
    ({"controller": {"k_initial": [1, 2]}}, r"controller.k_initial = \[1, 2\] must be a list of 3 numbers"),
    ({"controller": {"k_initial": [1, 2, "x"]}}, r"controller.k_initial\[2\] = 'x' must be a number"),
    ({"controller": {"k_min": [10, 1, 1], "k_max": [5, 50, 50]}}, r"k_min\[0\] = 10 exceeds"),
    ({"controller": {"kk": 1}}, "controller.kk is not a known setting"),
    ({"robot": {"mass": 0}}, "robot.mass = 0 is outside"),
    ({"simulation": {"counts_per_rev": 10.5}}, "simulation.counts_per_rev = 10.5 must be an integer"),
    ({"simulation": {"duration": float("nan")}}, "simulation.duration = nan must be finite"),
    ({"wheels": {}}, r"\[wheels\] is not a known section"),
    ({"plant": {"mode": "fast"}}, "plant.mode = 'fast' must be one of realtime, lockstep"),
    ({"injection": {"drop_tx": 1.5}}, r"injection.drop_tx = 1.5 is outside the allowed range \[0.0, 1.0\]"),
    ({"disturbance": [{"kind": "wind"}]}, r"disturbance\[0\].kind = 'wind' must be one of"),
    ({"disturbance": [{"kind": "sinusoids", "terms": [[2, 1, 1, 0]]}]}, r"disturbance\[0\].terms\[0\]"),
    ({"reference": {"kind": "waypoints", "waypoints": [[0, 0], [1, 1]]}}, "at least 3"),
])
def test_bad_values_are_refused_with_the_field_named(data, message):
    with pytest.raises(ScenarioError, match=message):
        scenario_from_dict(data)


def test_bad_files(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read scenario"):
        load_scenario(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[controller\nk4 = 1\n")
    with pytest.raises(ScenarioError, match="is not valid TOML"):
        load_scenario(bad)


def test_overrides_apply_in_toml_syntax(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text("[controller]\nk4 = 3.0\n")
    sc = load_scenario(f, ["controller.k4=7.5", "controller.switching=tanh", "controller.adaptive=false"])
    assert (sc.controller.k4, sc.controller.switching, sc.controller.adaptive) == (7.5, "tanh", False)
    with pytest.raises(ScenarioError, match=r"section\.key=value"):
        load_scenario(f, ["k4=1"])

