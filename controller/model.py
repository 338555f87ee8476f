"""Nominal robot model the controller uses: M̄, B̄ and B̄⁻¹ of eq. (3).

Dynamics (3) with C̄ = 0:  M̄ V̇ + δ = B̄ τ,  M̄ = diag(m, I),
B̄ = (1/R) [[1, 1], [B, −B]],  τ = (τ_R, τ_L) wheel torques [N·m],  2B the track width.
"""

from __future__ import annotations

from dataclasses import dataclass

from controller.settings import setting


@dataclass(frozen=True)
class RobotModel:
    """Nominal parameters the controller believes (may differ from the plant's true ones)."""

    mass: float = setting(1.0, "m, robot mass [kg]", 1e-6, 1e6)
    inertia: float = setting(2.0, "I, yaw moment of inertia about the centre [kg·m²]", 1e-6, 1e6)
    wheel_radius: float = setting(0.1, "R, wheel radius [m]", 1e-4, 10.0)
    half_track: float = setting(0.3, "B, half the distance between the drive wheels [m]", 1e-4, 10.0)

    def generalised_force(self, tau_r: float, tau_l: float) -> tuple[float, float]:
        """B̄ τ: wheel torques [N·m] → (force [N], yaw moment [N·m]) of eq. (3)."""
        r = self.wheel_radius
        return (tau_r + tau_l) / r, self.half_track * (tau_r - tau_l) / r

    def wheel_torques(self, force: float, moment: float) -> tuple[float, float]:
        """B̄⁻¹ u: (force [N], yaw moment [N·m]) → (τ_R, τ_L) [N·m].

        B̄⁻¹ = (R/2) [[1, 1/B], [1, −1/B]].
        """
        half_r = 0.5 * self.wheel_radius
        m_over_b = moment / self.half_track
        return half_r * (force + m_over_b), half_r * (force - m_over_b)

    def wheel_rates(self, v: float, omega: float) -> tuple[float, float]:
        """(v [m/s], ω [rad/s]) → wheel rates (ω_R, ω_L) [rad/s]: ω_R,L = (v ± Bω)/R."""
        r, b = self.wheel_radius, self.half_track
        return (v + b * omega) / r, (v - b * omega) / r

    def body_rates(self, rate_r: float, rate_l: float) -> tuple[float, float]:
        """Wheel rates (ω_R, ω_L) [rad/s] → (v [m/s], ω [rad/s]); inverse of ``wheel_rates``."""
        r = self.wheel_radius
        return 0.5 * r * (rate_r + rate_l), 0.5 * r * (rate_r - rate_l) / self.half_track
