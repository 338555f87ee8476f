"""Nonlinear disturbance observer, eq. (11), discretised exactly.

Continuous form (11):  ż = −L M̄⁻¹ (z − L x − B̄ τ),  F̂ = z − L x.
Substituting F̂ gives the observer's meaning: dF̂/dt = −L M̄⁻¹ (F̂ − (B̄τ − M̄ ẋ)), a first-order
filter of the momentum-balance disturbance B̄τ − M̄ẋ with pole p_i = L_i / M̄_i [1/s] per channel
(L and M̄ are diagonal). With x = V (as printed) B̄τ − M̄V̇ = δ, so F̂ tracks δ; with x = η = V − V_c
it is F = M̄V̇_c + δ, the "total disturbance" of eq. (10) that the paper's proof needs.

Discretisation: τ is held over a sample (ZOH), so integrating that filter over [t_k, t_k+T] with
the disturbance constant over the sample gives exactly
    F̂_{k+1} = d F̂_k + (1 − d) (B̄τ_k − M̄ (x_{k+1} − x_k) / T),   d = e^{−pT},
which is stable for every T (explicit Euler of (11) diverges for T > 2/p) and unbiased: the
form that holds x constant over the sample instead is off by −(pT/2)(B̄τ − δ) in steady state.
In z-form this is eq. (11) with L replaced by M̄(1 − e^{−pT})/T, which tends to L as T → 0.
"""

from __future__ import annotations

import math

INPUT_VELOCITY = "velocity"
INPUT_ETA = "eta"


class DisturbanceObserver:
    """Two-channel estimate F̂ [N, N·m] of (force, yaw moment) from x (V or η) and B̄τ."""

    __slots__ = ("d1", "d2", "dt", "f1", "f2", "m1", "m2", "p1", "p2", "u1", "u2", "use_eta",
                 "x1", "x2")

    def __init__(self, gains: tuple[float, float], inertia: tuple[float, float],
                 drive: str = INPUT_VELOCITY) -> None:
        if drive not in (INPUT_VELOCITY, INPUT_ETA):
            raise ValueError(f"observer input must be {INPUT_VELOCITY!r} or {INPUT_ETA!r}, not {drive!r}")
        self.m1, self.m2 = inertia
        self.p1, self.p2 = gains[0] / inertia[0], gains[1] / inertia[1]
        self.use_eta = drive == INPUT_ETA
        self.reset(0.0, 0.0)

    def reset(self, x1: float, x2: float, f1: float = 0.0, f2: float = 0.0) -> None:
        """Start from the estimate F̂ = (f1, f2) at the drive signal x = (x1, x2)."""
        self.f1, self.f2 = f1, f2
        self.x1, self.x2 = x1, x2
        self.u1 = self.u2 = 0.0
        self.dt = 0.0
        self.d1 = self.d2 = 1.0

    def estimate(self, x1: float, x2: float) -> tuple[float, float]:
        """F̂ at the current sample, whose drive signal (V or η) is x = (x1, x2)."""
        dt = self.dt
        if dt <= 0.0:
            return self.f1, self.f2
        d1, d2 = self.d1, self.d2
        meas1 = self.u1 - self.m1 * (x1 - self.x1) / dt
        meas2 = self.u2 - self.m2 * (x2 - self.x2) / dt
        return d1 * self.f1 + (1.0 - d1) * meas1, d2 * self.f2 + (1.0 - d2) * meas2

    def set_interval(self, dt: float) -> None:
        """The last held torque was applied for ``dt`` [s] (measured), not the interval announced
        at ``advance``: a real-time loop's sample instants jitter."""
        if dt > 0.0 and dt != self.dt and self.dt > 0.0:
            self.dt = dt
            self.d1, self.d2 = math.exp(-self.p1 * dt), math.exp(-self.p2 * dt)

    def advance(self, x1: float, x2: float, force: float, moment: float, dt: float) -> None:
        """Commit the current sample (drive signal x) and hold B̄τ = (force, moment) for ``dt`` [s]."""
        self.f1, self.f2 = self.estimate(x1, x2)
        self.x1, self.x2 = x1, x2
        self.u1, self.u2 = force, moment
        if dt != self.dt:
            self.dt = dt
            self.d1, self.d2 = math.exp(-self.p1 * dt), math.exp(-self.p2 * dt)
