"""Kanayama kinematic law, eq. (6) / (8), and the kinematic Lyapunov function (7)."""

from __future__ import annotations

import math


def kanayama_velocity(e1: float, e2: float, e3: float, v_r: float, omega_r: float,
                      k1: float, k2: float, k3: float) -> tuple[float, float]:
    """Eq. (8): virtual velocity V_c = (v_c [m/s], ω_c [rad/s]).

    v_c = k1 e1 + v_r cos e3,  ω_c = ω_r + v_r (k2 e2 + k3 sin e3).
    """
    return k1 * e1 + v_r * math.cos(e3), omega_r + v_r * (k2 * e2 + k3 * math.sin(e3))


def kinematic_lyapunov(e1: float, e2: float, e3: float, k2: float) -> float:
    """Eq. (7): J1 = (e1² + e2²)/2 + (1 − cos e3)/k2 ≥ 0."""
    return 0.5 * (e1 * e1 + e2 * e2) + (1.0 - math.cos(e3)) / k2
