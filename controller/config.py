"""Controller configuration: every gain of the paper and every choice the paper leaves open.

Defaults are the paper's simulation (section "Simulation"); ranges are checked on load by
``tools/scenario.py``. See ``scenarios/paper.toml`` for the same settings with commentary.
"""

from __future__ import annotations

from dataclasses import dataclass

from controller.gain_tuner import SIGN_GRADIENT, SIGN_PRINTED
from controller.observer import INPUT_ETA, INPUT_VELOCITY
from controller.settings import setting
from controller.torque_law import LAW_CONSISTENT, LAW_PRINTED, SWITCH_SIGN, SWITCH_TANH
from controller.velocity_estimation import FINITE_DIFFERENCE, TRACKING_LOOP

GAIN_INPUT_MEASURED = "measured"
GAIN_INPUT_COMMANDED = "commanded"


@dataclass(frozen=True)
class ControllerConfig:
    """Settings of the tracking controller (kinematic law, tuner, observer, torque law)."""

    k_initial: tuple[float, float, float] = setting(
        (5.0, 5.0, 5.0), "initial Kanayama gains k1 [1/s], k2 [1/m²], k3 [1/m] (eq. 6)", 0.0, 1e4, length=3)
    k4: float = setting(5.0, "torque-law damping gain k4 of eq. (12) [N·s/m, N·m·s]", 0.0, 1e4)
    k5: float = setting(5.0, "torque-law switching gain k5 of eq. (12) [N, N·m]", 0.0, 1e4)
    adaptive: bool = setting(True, "tune k1, k2, k3 online (false: fixed gains)")
    learning_rates: tuple[float, float, float] = setting(
        (20.0, 1.0, 1.0), "learning rates λ1, λ2, λ3 of the gain rules", 0.0, 1e4, length=3)
    activation_a: float = setting(1.0, "shape parameter a of the activation g(x) [s/m or s]", 1e-6, 1e3)
    k_min: tuple[float, float, float] = setting(
        (1.0, 1.0, 1.0), "lower projection bounds of k1, k2, k3 (k2 > 0 always: 1/k2 in eq. 12); "
        "the printed rules only ever lower k1 and k2, so this floor is where they end after a large offset",
        1e-6, 1e4, length=3)
    k_max: tuple[float, float, float] = setting(
        (50.0, 50.0, 50.0), "upper projection bounds of k1, k2, k3", 1e-6, 1e6, length=3)
    gain_sign: str = setting(SIGN_PRINTED, "sign of ġ in the gain rules: as printed, or "
                             "consistent with the printed g(x) = −tanh(ax)/a",
                             choices=(SIGN_PRINTED, SIGN_GRADIENT))
    gain_input: str = setting(GAIN_INPUT_MEASURED, "velocities fed to ġ: the measured V (the "
                              "paper's ġ(v), ġ(ω)) or the commanded V_c",
                              choices=(GAIN_INPUT_MEASURED, GAIN_INPUT_COMMANDED))
    observer_gain: tuple[float, float] = setting(
        (50.0, 50.0), "diagonal of the observer gain L of eq. (11) [kg/s, kg·m²/s]", 1e-6, 1e6, length=2)
    observer_input: str = setting(INPUT_VELOCITY, "signal driving observer (11): V as printed "
                                  "(estimates δ) or η (estimates F = M̄V̇_c + δ)",
                                  choices=(INPUT_VELOCITY, INPUT_ETA))
    torque_law: str = setting(LAW_CONSISTENT, "eq. (12) with the Lyapunov-consistent parentheses, "
                              "or as printed (comparison only)", choices=(LAW_CONSISTENT, LAW_PRINTED))
    switching: str = setting(SWITCH_SIGN, "switching term of eq. (12): sign(η) as printed, or "
                             "the boundary layer tanh(η/ε)", choices=(SWITCH_SIGN, SWITCH_TANH))
    boundary_layer: float = setting(0.05, "boundary-layer width ε of tanh(η/ε) [m/s, rad/s]", 1e-9, 1e3)
    velocity_estimator: str = setting(TRACKING_LOOP, "wheel-rate estimator on encoder counts "
                                      "(digital loop only)", choices=(FINITE_DIFFERENCE, TRACKING_LOOP))
    estimator_bandwidth_hz: float = setting(40.0, "bandwidth of the tracking-loop estimator [Hz]", 0.1, 1e4)
    estimator_feedforward: bool = setting(True, "feed the model's predicted wheel acceleration "
                                          "(from the applied torque and F̂) into the tracking loop")

    @property
    def epsilon(self) -> float:
        """Boundary-layer width actually used: 0 selects sign(η)."""
        return self.boundary_layer if self.switching == SWITCH_TANH else 0.0

    def check(self) -> None:
        """Cross-field rules the per-field ranges cannot express."""
        for i, (lo, hi) in enumerate(zip(self.k_min, self.k_max)):
            if lo > hi:
                raise ValueError(f"controller.k_min[{i}] = {lo} exceeds controller.k_max[{i}] = {hi}")
