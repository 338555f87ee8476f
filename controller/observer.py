"""Nonlinear disturbance observer, eq. (11).

    ż = −L M̄⁻¹ (z − L x − B̄ τ),   F̂ = z − L x,
with x = V (as printed): then dF̂/dt = −L M̄⁻¹ (F̂ − δ), so F̂ tracks δ; or x = η = V − V_c:
then dF̂/dt = −L M̄⁻¹ (F̂ − F), F = M̄ V̇_c + δ, the "total disturbance" the paper's proof needs.
L and M̄ are diagonal, so each channel is a first-order filter with pole L_i / M̄_i [1/s].

Discretisation: with x and τ held over a sample (zero-order hold), the linear ODE is solved
exactly, z⁺ = u + e^{−(L_i/M̄_i) T} (z − u), u = L x + B̄ τ; this is stable for any T, where the
explicit Euler step diverges for T > 2 M̄_i / L_i.
"""

from __future__ import annotations

import math

INPUT_VELOCITY = "velocity"
INPUT_ETA = "eta"


class DisturbanceObserver:
    """Two-channel observer state z [N, N·m] for (force, yaw moment)."""

    __slots__ = ("l1", "l2", "p1", "p2", "z1", "z2", "use_eta", "_t", "_decay")

    def __init__(self, gains: tuple[float, float], inertia: tuple[float, float],
                 drive: str = INPUT_VELOCITY) -> None:
        if drive not in (INPUT_VELOCITY, INPUT_ETA):
            raise ValueError(f"observer input must be {INPUT_VELOCITY!r} or {INPUT_ETA!r}, not {drive!r}")
        self.l1, self.l2 = gains
        self.p1, self.p2 = gains[0] / inertia[0], gains[1] / inertia[1]
        self.use_eta = drive == INPUT_ETA
        self.z1 = self.z2 = 0.0
        self._t = -1.0
        self._decay = (0.0, 0.0)

    def reset(self, x1: float, x2: float, f1: float = 0.0, f2: float = 0.0) -> None:
        """Start with estimate F̂ = (f1, f2) for the drive signal (x1, x2)."""
        self.z1, self.z2 = f1 + self.l1 * x1, f2 + self.l2 * x2

    def estimate(self, x1: float, x2: float) -> tuple[float, float]:
        """F̂ = z − L x for the drive signal x (V or η) [N, N·m]."""
        return self.z1 - self.l1 * x1, self.z2 - self.l2 * x2

    def advance(self, x1: float, x2: float, force: float, moment: float, dt: float) -> None:
        """Propagate z over ``dt`` [s] with x and B̄τ = (force, moment) held (exact ZOH)."""
        if dt != self._t:
            self._t = dt
            self._decay = (math.exp(-self.p1 * dt), math.exp(-self.p2 * dt))
        u1 = self.l1 * x1 + force
        u2 = self.l2 * x2 + moment
        d1, d2 = self._decay
        self.z1 = u1 + d1 * (self.z1 - u1)
        self.z2 = u2 + d2 * (self.z2 - u2)
