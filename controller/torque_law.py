"""Backstepping torque law, eq. (12), in two forms.

Lyapunov-consistent (default): the parentheses that make the paper's own derivation of V̇ hold,
    τ = B̄⁻¹ ( −k4 η − k5 s(η) + (e1, sin e3 / k2)ᵀ + F̂ ),
giving V̇ = −k1 e1² − v_r (k3/k2) sin² e3 − k4 ηᵀη − k5 ηᵀs(η) + ηᵀF̃ for fixed gains.
As printed (for comparison only): τ = B̄⁻¹(−k4 η − k5 s(η)) + (e1, sin e3 / k2)ᵀ + F̂, which adds
metres, radians and newtons directly to wheel torques.
s(η) is sign(η) or the boundary layer tanh(η/ε).
"""

from __future__ import annotations

import math

from controller.model import RobotModel

LAW_CONSISTENT = "consistent"
LAW_PRINTED = "printed"
SWITCH_SIGN = "sign"
SWITCH_TANH = "tanh"


def switching(x: float, epsilon: float) -> float:
    """sign(x) for ε = 0, else the boundary layer tanh(x/ε)."""
    if epsilon <= 0.0:
        return 1.0 if x > 0.0 else -1.0 if x < 0.0 else 0.0
    return math.tanh(x / epsilon)


def torque_consistent(model: RobotModel, eta1: float, eta2: float, e1: float, e3: float,
                      k2: float, k4: float, k5: float, f1: float, f2: float,
                      epsilon: float) -> tuple[float, float]:
    """Eq. (12), Lyapunov-consistent: wheel torques (τ_R, τ_L) [N·m]."""
    u1 = -k4 * eta1 - k5 * switching(eta1, epsilon) + e1 + f1
    u2 = -k4 * eta2 - k5 * switching(eta2, epsilon) + math.sin(e3) / k2 + f2
    return model.wheel_torques(u1, u2)


def torque_printed(model: RobotModel, eta1: float, eta2: float, e1: float, e3: float,
                   k2: float, k4: float, k5: float, f1: float, f2: float,
                   epsilon: float) -> tuple[float, float]:
    """Eq. (12) exactly as printed (dimensionally inconsistent; comparison only)."""
    t1, t2 = model.wheel_torques(-k4 * eta1 - k5 * switching(eta1, epsilon),
                                 -k4 * eta2 - k5 * switching(eta2, epsilon))
    return t1 + e1 + f1, t2 + math.sin(e3) / k2 + f2
