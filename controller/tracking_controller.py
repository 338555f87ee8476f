"""The complete tracking controller: eq. (4) → (8) → (9) → (11) → (12), plus the gain tuner.

One control step is two calls, so that the observer is fed the torque that was really applied
(after the drive's quantisation and saturation), as on hardware:

    out = ctrl.compute(ref, x, y, theta, v, omega)    # τ from the current state
    ctrl.advance(out, tau_r_applied, tau_l_applied, T)  # observer and gains to the next sample

``actuation_delay_samples`` says how many sample periods pass between a command and its
application: 0 for a drive that applies at once, 1 for CiA 402 synchronous RPDOs (a torque sent
after SYNC k takes effect at SYNC k+1). The observer's momentum balance and the estimator's
feed-forward use the torque actually held over each interval, not the one just computed.
"""

from __future__ import annotations

import collections
import math
from typing import NamedTuple

from controller.config import GAIN_INPUT_MEASURED, ControllerConfig
from controller.gain_tuner import GainTuner
from controller.kanayama import kanayama_velocity
from controller.model import RobotModel
from controller.observer import DisturbanceObserver
from controller.posture import posture_error
from controller.reference import ReferenceSample
from controller.torque_law import LAW_CONSISTENT, torque_consistent, torque_printed


class ControlOutput(NamedTuple):
    """Everything one step computed (SI units): errors, gains, V_c, η, F̂ and wheel torques."""

    e1: float
    e2: float
    e3: float
    k1: float
    k2: float
    k3: float
    v_c: float
    omega_c: float
    eta1: float
    eta2: float
    f1: float
    f2: float
    tau_r: float
    tau_l: float
    v_r: float
    v: float
    omega: float


class TrackingController:
    """Kanayama law with online gains, disturbance observer and backstepping torque law."""

    def __init__(self, config: ControllerConfig, model: RobotModel, actuation_delay_samples: int = 0) -> None:
        config.check()
        if actuation_delay_samples < 0:
            raise ValueError("actuation_delay_samples must be >= 0")
        # commands in flight to the actuators, oldest first: (force, moment) [N, N·m]
        self._in_flight = collections.deque([(0.0, 0.0)] * actuation_delay_samples)
        self.config, self.model = config, model
        self.gains = GainTuner(config.k_initial, config.learning_rates, config.activation_a,
                               tuple(zip(config.k_min, config.k_max)), config.gain_sign,
                               config.adaptive)
        self.observer = DisturbanceObserver(config.observer_gain, (model.mass, model.inertia),
                                            config.observer_input)
        self._law = torque_consistent if config.torque_law == LAW_CONSISTENT else torque_printed
        self._eps = config.epsilon
        self._measured_gain_input = config.gain_input == GAIN_INPUT_MEASURED
        self._applied = (0.0, 0.0)  # B̄τ held over the last sample [N, N·m]
        self._vc_prev: tuple[float, float] | None = None
        self._vc_rate = (0.0, 0.0)
        self._last_estimate = (0.0, 0.0)

    def retune(self, config: ControllerConfig) -> None:
        """Take the tunables of ``config`` between two steps (gains k4, k5, ε, the learning rates,
        the activation, the gain bounds); what shapes the state (k_initial, observer gain, the
        estimator) stays as started."""
        config.check()
        self.config = config
        self._eps = config.epsilon
        self.gains.lambdas, self.gains.a = config.learning_rates, config.activation_a
        self.gains.bounds = tuple(zip(config.k_min, config.k_max))

    def start(self, v: float, omega: float) -> None:
        """Initialise the observer so that F̂ = 0 at the first sample for the state (v, ω)."""
        if self.observer.use_eta:
            self.observer.reset(0.0, 0.0)
        else:
            self.observer.reset(v, omega)

    def compute(self, ref: ReferenceSample, x: float, y: float, theta: float, v: float,
                omega: float, dt: float | None = None) -> ControlOutput:
        """Torques for the pose (x, y, θ) [m, m, rad] and velocity (v, ω) [m/s, rad/s].

        ``dt`` [s]: the measured time since the previous sample, where it differs from the period
        announced to ``advance`` (real-time jitter); the observer then uses it.
        """
        if dt is not None:
            self.observer.set_interval(dt)
        e1, e2, e3 = posture_error(ref.x, ref.y, ref.theta, x, y, theta)
        g = self.gains
        k1, k2, k3 = g.k1, g.k2, g.k3
        v_c, w_c = kanayama_velocity(e1, e2, e3, ref.v, ref.omega, k1, k2, k3)
        eta1, eta2 = v - v_c, omega - w_c
        obs = self.observer
        f1, f2 = obs.estimate(eta1, eta2) if obs.use_eta else obs.estimate(v, omega)
        cfg = self.config
        tau_r, tau_l = self._law(self.model, eta1, eta2, e1, e3, k2, cfg.k4, cfg.k5, f1, f2,
                                 self._eps)
        return ControlOutput(e1, e2, e3, k1, k2, k3, v_c, w_c, eta1, eta2, f1, f2, tau_r, tau_l,
                             ref.v, v, omega)

    def advance(self, out: ControlOutput, tau_r: float, tau_l: float, dt: float) -> None:
        """Propagate observer (11) and the gain tuner over ``dt`` [s] with the applied torques."""
        command = self.model.generalised_force(tau_r, tau_l)
        if self._in_flight:
            self._in_flight.append(command)
            command = self._in_flight.popleft()
        force, moment = self._applied = command
        if self.observer.use_eta:
            self.observer.advance(out.eta1, out.eta2, force, moment, dt)
            self._track_vc_rate(out.v_c, out.omega_c, dt)
        else:
            self.observer.advance(out.v, out.omega, force, moment, dt)
        self._last_estimate = (out.f1, out.f2)
        if self._measured_gain_input:
            v_in, w_in = out.v, out.omega
        else:
            v_in, w_in = out.v_c, out.omega_c
        self.gains.update(out.e1, out.e2, out.e3, out.v_r, v_in, w_in, dt)

    def _track_vc_rate(self, v_c: float, w_c: float, dt: float) -> None:
        prev = self._vc_prev
        if prev is not None and dt > 0.0:
            self._vc_rate = ((v_c - prev[0]) / dt, (w_c - prev[1]) / dt)
        self._vc_prev = (v_c, w_c)

    def predicted_acceleration(self) -> tuple[float, float]:
        """Model prediction of V̇ = M̄⁻¹(B̄τ − δ̂) over the sample just ended [m/s², rad/s²].

        δ̂ is F̂ for the V-driven observer and F̂ − M̄V̇_c for the η-driven one.
        """
        m, inertia = self.model.mass, self.model.inertia
        d1, d2 = self._last_estimate
        if self.observer.use_eta:
            d1 -= m * self._vc_rate[0]
            d2 -= inertia * self._vc_rate[1]
        force, moment = self._applied
        a1, a2 = (force - d1) / m, (moment - d2) / inertia
        if math.isfinite(a1) and math.isfinite(a2):
            return a1, a2
        return 0.0, 0.0
