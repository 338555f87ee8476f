"""The digital control step of a sampled controller on wheel encoders: unwrap → estimate (or
predict) → control → advance. Pure maths: the firmware runs it on the drives' TPDOs and
``wmr-hil simulate --mode digital`` on the plant's encoders, so both compute the very same thing.

One sample k::

    state = step.measure(count_r, count_l, t, dt)   # a fresh sample at trajectory time t [s]
    state = step.predict()                          # or: no sample, one period on by the model
    out = step.control(state)                       # τ of eqs. (4) → (12) at the control time
    step.advance(out, tau_r_applied, tau_l_applied) # observer + gains with the applied torques

A missing sample is predicted through: the pose moves by the last velocity, the velocity by the
model acceleration M̄⁻¹(B̄τ − δ̂) (``TrackingController.predicted_acceleration``), so that the
controller, its actuation pipeline and the observer stay in step with drives that apply a command
at every SYNC regardless. The estimator is not fed a predicted step; the next fresh sample covers
the whole interval since the last one (its ``dt``).
"""

from __future__ import annotations

import math

from controller.config import ControllerConfig
from controller.model import RobotModel
from controller.reference import Trajectory
from controller.state_estimation import EncoderStateEstimator
from controller.tracking_controller import ControlOutput, TrackingController

State = tuple[float, float, float, float, float]  # (X [m], Y [m], θ [rad], v [m/s], ω [rad/s])


class CountUnwrapper:
    """A 32-bit position counter (0x6064) → an unbounded count (wraps at ±2³¹)."""

    def __init__(self, first: int) -> None:
        self._last = first
        self.count = first

    def update(self, position: int) -> int:
        self.count += ((position - self._last + 2**31) % 2**32) - 2**31
        self._last = position
        return self.count


class DigitalControlStep:
    """Estimator + tracking controller sampled at ``period_s``, started at trajectory time 0 from
    ``pose`` with the counts ``counts`` and zero velocity (the firmware knows where the robot
    starts, not how fast it moves). ``signs``: ±1 per wheel, raw position → forward count.
    ``delay_samples``: whole periods between a command and its
    application (1 for CiA 402 synchronous RPDOs)."""

    def __init__(self, config: ControllerConfig, model: RobotModel, trajectory: Trajectory, counts_per_rev: int,
                 period_s: float, pose: tuple[float, float, float], positions: tuple[int, int],
                 signs: tuple[int, int] = (1, 1), delay_samples: int = 1) -> None:
        self.period = period_s
        self.signs = signs
        self._unwrap = (CountUnwrapper(positions[0]), CountUnwrapper(positions[1]))
        counts = (positions[0] * signs[0], positions[1] * signs[1])
        self.trajectory = trajectory
        self.estimator = EncoderStateEstimator(model, counts_per_rev, config.velocity_estimator,
                                               config.estimator_bandwidth_hz, pose, counts, (0.0, 0.0),
                                               config.estimator_feedforward)
        self.controller = TrackingController(config, model, actuation_delay_samples=delay_samples)
        self.controller.start(0.0, 0.0)
        self.t = 0.0            # control time: the trajectory time the reference is sampled at [s]
        self.state: State = (*pose, 0.0, 0.0)
        self._dt: float | None = None  # interval since the previous control step [s] (None: the first)
        self.predicted = 0      # steps predicted through

    def counts(self, position_r: int, position_l: int) -> tuple[int, int]:
        """Raw 32-bit positions (0x6064) → unbounded wheel counts, forward positive (``signs``)."""
        return self._unwrap[0].update(position_r) * self.signs[0], self._unwrap[1].update(position_l) * self.signs[1]

    def measure(self, count_r: int, count_l: int, t: float, dt: float) -> State:
        """A fresh sample taken at trajectory time ``t`` [s], ``dt`` [s] after the previous fresh one."""
        self.state = self.estimator.update(count_r, count_l, dt, self.controller.predicted_acceleration())
        self._dt = t - self.t
        self.t = t
        return self.state

    def predict(self) -> State:
        """No sample this period: the state one period on from the last one, by the model."""
        dt = self.period
        x, y, th, v, w = self.state
        a, b = self.controller.predicted_acceleration()
        mid = th + 0.5 * w * dt
        self.state = (x + v * dt * math.cos(mid), y + v * dt * math.sin(mid), th + w * dt, v + a * dt, w + b * dt)
        self._dt = dt
        self.t += dt
        self.predicted += 1
        return self.state

    def control(self, state: State) -> ControlOutput:
        """The torques for ``state`` (normally ``self.state``; a test hook may alter it) at ``self.t``."""
        x, y, th, v, w = state
        return self.controller.compute(self.trajectory.sample(self.t), x, y, th, v, w, self._dt)

    def reference(self):
        """The reference sample at the control time."""
        return self.trajectory.sample(self.t)

    def advance(self, out: ControlOutput, tau_r: float, tau_l: float) -> None:
        """Propagate observer and gains over one period with the torques really applied [N·m]."""
        self.controller.advance(out, tau_r, tau_l, self.period)
