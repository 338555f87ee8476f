"""Closed loop on the paper scenario, in process: convergence, floors, variants, robustness.

Two kinds of assertion. Properties that hold whatever the exact numbers (convergence below a
bound, one variant better than another, a floor reached by both): these are the tests. Next to
them, ``MEASURED``: values copied from a run of this code (commit ba4af0d; the runs are
deterministic), REGRESSION values, not derived — a band around each is wide enough for
floating-point differences between machines and narrow enough that a changed controller shows.
A failure of a regression value alone means "the numbers moved": check the properties, then
re-measure.
"""

import functools

import pytest

from tools.scenario import apply_override, scenario_from_dict
from tools.tracking.metrics import compute_metrics
from tools.tracking.simulation import run_simulation


@functools.cache
def metrics(*overrides: str) -> dict:
    data: dict = {}
    for item in overrides:
        apply_override(data, item)
    return compute_metrics(run_simulation(scenario_from_dict(data)))


# regression values (measured, see the module docstring)
MEASURED = {
    "continuous settling_time_s": 3.21,
    "digital settling_time_s": 3.18,
    "digital rms_error_tail": 2.70e-4,
    "finite_difference rms_error_last10s": 5.49e-3,
    "adaptive final_gains": [3.333, 4.928, 4.987],
    "digital adaptive iae e1": 0.625,
    "digital fixed iae e1": 0.490,
    "continuous adaptive iae e1": 0.623,
    "continuous fixed iae e1": 0.489,
    "observer_rms_vs_delta": [0.006, 0.229],
}

CONT = "simulation.mode='continuous'"
FIXED = "controller.adaptive=false"


def test_continuous_mode_converges():
    m = metrics(CONT)
    assert m["max_error_last5s"] < 1e-3          # measured 6.7e-5
    assert m["final_error_norm"] < 1e-4          # measured 2.5e-5
    assert m["settling_time_s"] == pytest.approx(MEASURED["continuous settling_time_s"], abs=0.05)


def test_digital_1khz_4096_counts_floor():
    m = metrics()
    # the quantised loop converges to a floor (rms |e| over the second half), not to zero
    assert m["rms_error_tail"] == pytest.approx(MEASURED["digital rms_error_tail"], rel=0.2)
    assert m["rms_error_tail"] > 5 * metrics(CONT)["rms_error_tail"]  # measured 8.5x
    assert m["max_error_last5s"] < 6e-4          # measured 4.2e-4
    assert m["settling_time_s"] == pytest.approx(MEASURED["digital settling_time_s"], abs=0.1)


def test_tracking_loop_floor_is_lower_than_finite_difference():
    fd = metrics("controller.velocity_estimator='finite_difference'")
    tl = metrics()
    assert fd["rms_error_last10s"] == pytest.approx(MEASURED["finite_difference rms_error_last10s"], rel=0.1)
    assert fd["rms_error_last10s"] > 10 * tl["rms_error_last10s"]   # measured 20x
    # F̂ through finite differences is dominated by quantisation noise × L
    assert fd["observer_rms_vs_delta"][0] > 20 * tl["observer_rms_vs_delta"][0]


def test_fixed_versus_adaptive_gains():
    adaptive, fixed = metrics(), metrics(FIXED)
    # the printed rule only lowers k1 (5 → 3.33) and k2 (5 → 4.93): a slower e1 transient
    assert adaptive["final_gains"] == pytest.approx(MEASURED["adaptive final_gains"], abs=0.02)
    assert all(k < 5.0 for k in adaptive["final_gains"])      # property: the rule only lowers gains
    assert fixed["final_gains"] == [5.0, 5.0, 5.0]
    assert adaptive["iae"][0] == pytest.approx(MEASURED["digital adaptive iae e1"], rel=0.03)
    assert fixed["iae"][0] == pytest.approx(MEASURED["digital fixed iae e1"], rel=0.03)
    assert adaptive["iae"][0] > 1.2 * fixed["iae"][0]
    # both reach the same quantisation floor
    assert adaptive["rms_error_tail"] == pytest.approx(fixed["rms_error_tail"], rel=0.25)


def test_continuous_fixed_versus_adaptive():
    adaptive, fixed = metrics(CONT), metrics(CONT, FIXED)
    assert adaptive["iae"][0] == pytest.approx(MEASURED["continuous adaptive iae e1"], rel=0.03)
    assert fixed["iae"][0] == pytest.approx(MEASURED["continuous fixed iae e1"], rel=0.03)
    assert adaptive["iae"][0] > fixed["iae"][0]                      # property: lowered k1, slower e1
    assert adaptive["settling_time_s"] < fixed["settling_time_s"]   # 3.21 s vs 3.34 s


def test_observer_tracks_delta():
    m = metrics(CONT)
    # δ2 = cos 3t + 2 sin 4t through a 25 rad/s first-order filter lags by ≈ 0.23 rms
    assert m["observer_rms_vs_delta"] == pytest.approx(MEASURED["observer_rms_vs_delta"], abs=0.01)
    # property: the lag error is below the lag of a first-order 25 rad/s filter on δ2 alone,
    # rms of |jω/(jω+25)|·A over cos 3t (A=1) and 2 sin 4t (A=2): √((3/√634)²/2 + (8/√641)²/2) = 0.239
    assert m["observer_rms_vs_delta"][1] < 0.239 + 0.01


@pytest.mark.parametrize("overrides", [
    ("initial.pose=[2.4,-2,0]",),
    ("initial.velocity=[1,1]",),
    ("robot.mass=1.2", "robot.inertia=2.4"),
    ("robot.mass=0.8", "robot.inertia=1.6"),
])
def test_default_configuration_is_robust(overrides):
    m = metrics(*overrides)
    assert m["max_error_last5s"] < 1e-3
    assert m["settling_time_s"] < 7.0


def test_doubled_offset_without_gain_floor_does_not_converge():
    # the printed gain rule drives k1 to whatever floor exists; at 0.01 e1 barely decays
    m = metrics("initial.pose=[2.4,-2,0]", "controller.k_min=[0.01,0.01,0.01]")
    assert m["min_gains"][0] == pytest.approx(0.01)
    assert m["max_error_last5s"] > 0.05          # measured 0.078


@pytest.mark.parametrize("overrides", [(), (CONT,), (FIXED,)])
def test_printed_torque_law_fails(overrides):
    m = metrics("controller.torque_law='printed'", *overrides)
    assert m["rms_error_tail"] > 0.5             # measured 0.78 … 1.63
    assert m["settling_time_s"] == pytest.approx(20.0)


def test_eta_driven_observer_estimates_total_disturbance():
    m = metrics("controller.observer_input='eta'")
    assert m["max_error_last5s"] < 1e-3
    # F̂ driven by η estimates the total F = M̄V̇c + δ better than F̂ driven by the velocity does
    velocity_driven = metrics()
    assert all(a < b for a, b in zip(m["observer_rms_vs_total"], velocity_driven["observer_rms_vs_total"]))


def test_runs_are_deterministic():
    a = run_simulation(scenario_from_dict({"simulation": {"duration": 2.0}}))
    b = run_simulation(scenario_from_dict({"simulation": {"duration": 2.0}}))
    assert a.data.tobytes() == b.data.tobytes()


def test_actuation_delay_degrades_tracking():
    m = metrics("simulation.actuation_delay=0.004")
    assert m["rms_error_tail"] > metrics()["rms_error_tail"]
    assert m["max_error_last5s"] < 0.05
