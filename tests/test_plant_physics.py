"""Rigid-body plant (1) + (3): exact solutions, RK4 order, disturbances, encoder."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from plant_emulator.disturbances import (
    Constant,
    DisturbanceConfig,
    PaperDisturbance,
    RandomWalk,
    Sinusoids,
    StepPush,
    Sum,
    build_disturbance,
)
from plant_emulator.encoder import IncrementalEncoder
from plant_emulator.robot import InitialState, RobotParameters, RobotPlant


def plant(pose=(0.0, 0.0, 0.0), vel=(0.0, 0.0), dist=None, step=1e-3):
    return RobotPlant(RobotParameters(), InitialState(pose, vel), dist or Constant(0, 0), step)


def test_free_rolling_is_an_exact_circle():
    p = plant(vel=(1.0, 1.0))
    p.advance(0.0, 0.0, math.pi / 2)
    assert (p.x, p.y, p.theta) == pytest.approx((1.0, 1.0, math.pi / 2), abs=1e-10)
    assert p.wheel_angles() == pytest.approx(((math.pi / 2 + 0.3 * math.pi / 2) / 0.1,
                                              (math.pi / 2 - 0.3 * math.pi / 2) / 0.1), abs=1e-8)


def test_constant_torque_accelerates_by_newton():
    # τ_R = τ_L = 0.1 N·m → force 2 N, minus δ1 = 0.5 N: v̇ = 1.5 m/s² on m = 1 kg
    p = plant(dist=Constant(0.5, 0.0))
    p.advance(0.1, 0.1, 2.0)
    assert p.v == pytest.approx(3.0, abs=1e-12)
    assert p.x == pytest.approx(0.5 * 1.5 * 4.0, abs=1e-12)
    assert p.omega == 0.0


def test_yaw_moment_on_inertia():
    # τ_R = −τ_L = 0.2: moment B(0.4)/R = 1.2 N·m on I = 2 → ω̇ = 0.6 rad/s²
    p = plant()
    p.advance(0.2, -0.2, 1.0)
    assert p.omega == pytest.approx(0.6, abs=1e-12)
    assert p.theta == pytest.approx(0.3, abs=1e-12)


def test_rk4_is_fourth_order():
    def final(step):
        p = plant(vel=(0.5, 0.8), dist=PaperDisturbance(), step=step)
        for k in range(20):
            p.advance(0.05 * math.sin(k), 0.05 * math.cos(k), 0.1)
        return np.array([p.x, p.y, p.theta, p.v, p.omega])
    ref = final(1e-4)
    err1 = np.max(np.abs(final(0.02) - ref))
    err2 = np.max(np.abs(final(0.01) - ref))
    assert 12 < err1 / err2 < 20  # 2⁴ = 16


def test_advance_splits_into_equal_steps():
    p = plant(vel=(1.0, 0.0))
    p.advance(0.0, 0.0, 0.0025)
    assert p.t == pytest.approx(0.0025)
    assert p.x == pytest.approx(0.0025)


def test_paper_disturbance_values():
    d = PaperDisturbance()
    assert d.value(0.0) == pytest.approx((1.0, 1.0))
    expected = (math.sqrt(2), math.cos(1.5 * math.pi) + 2 * math.sin(2 * math.pi))
    assert d.value(math.pi / 2) == pytest.approx(expected)


@pytest.mark.parametrize("model", [
    PaperDisturbance(), Constant(1.0, -2.0), Sinusoids([(0, 1.0, 0.5, 0.1), (1, 2.0, 2.0, 0.0)]),
    RandomWalk((0.5, 1.0), 7, 10.0), StepPush(3.0, -1.0, 2.0, 1.5),
    Sum([PaperDisturbance(), StepPush(1.0, 1.0, 1.0, 1.0)])])
def test_table_equals_pointwise(model):
    times = np.linspace(0.0, 9.0, 301)
    table = model.table(times)
    for t, row in zip(times, table):
        assert model.value(float(t)) == pytest.approx(tuple(row), abs=1e-12)


def test_random_walk_is_reproducible_and_seeded():
    a, b, c = RandomWalk((1, 1), 3, 5.0), RandomWalk((1, 1), 3, 5.0), RandomWalk((1, 1), 4, 5.0)
    assert a.value(2.345) == b.value(2.345)
    assert a.value(2.345) != c.value(2.345)
    assert a.value(0.0) == (0.0, 0.0)


def test_step_push_window():
    s = StepPush(3.0, -1.0, 2.0, 1.5)
    assert (s.value(1.999), s.value(2.0), s.value(3.499), s.value(3.5)) == ((0, 0), (3, -1), (3, -1), (0, 0))


def test_build_disturbance_sums_components():
    d = build_disturbance([DisturbanceConfig("paper"), DisturbanceConfig("constant", force=1.0)], 5.0)
    assert d.value(0.0) == pytest.approx((2.0, 1.0))
    assert build_disturbance([DisturbanceConfig("none")], 5.0).value(1.0) == (0.0, 0.0)


@given(st.floats(-1000, 1000, allow_nan=False))
def test_encoder_floors_to_whole_counts(angle):
    enc = IncrementalEncoder(4096)
    n = enc.count(angle)
    assert n * 2 * math.pi / 4096 <= angle + 1e-9
    assert angle < (n + 1) * 2 * math.pi / 4096 + 1e-9


def test_encoder_values():
    enc = IncrementalEncoder(4096)
    assert (enc.count(0.0), enc.count(2 * math.pi), enc.count(-1e-9)) == (0, 4096, -1)
    with pytest.raises(ValueError):
        IncrementalEncoder(0)
