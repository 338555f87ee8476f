"""Wheel angular-velocity estimation from quantised encoder counts.

Two estimators behind one interface, ``update(count, dt, accel) -> rate [rad/s]``:

* ``FiniteDifference``: ω̂ = 2π Δn / (N T). Its quantisation noise is one count per sample,
  2π/(N T) — 1.53 rad/s at 4096 counts/rev and 1 kHz — which the observer (11) multiplies by L.
* ``TrackingLoop``: the type-2 angle tracking loop that servo-drive firmware runs
  (a phase-locked loop on the encoder angle, i.e. a steady-state α-β/Kalman filter):
      predict  φ⁻ = φ̂ + ω̂ T + a T²/2,   ω⁻ = ω̂ + a T
      correct  ε = φ_meas − φ⁻,  φ̂ = φ⁻ + k_p T ε,  ω̂ = ω⁻ + k_i T ε
  with the gains placing both discrete poles at z = e^{−ω_n T} (ω_n = 2π × bandwidth):
  α = k_p T = 1 − z², β = k_i T² = (1 − z)², stable for every bandwidth and sample time
  (the continuous mapping k_p = 2ω_n, k_i = ω_n² leaves the α-β stability region
  β < 4 − 2α once ω_n T exceeds about 0.6). ``a`` [rad/s²] is an optional
  acceleration feed-forward (from the torque command and the model), which removes the lag a
  type-2 loop has under acceleration without widening its noise bandwidth.
"""

from __future__ import annotations

import math
from typing import Protocol

FINITE_DIFFERENCE = "finite_difference"
TRACKING_LOOP = "tracking_loop"


class RateEstimator(Protocol):
    def update(self, count: int, dt: float, accel: float = 0.0) -> float:
        """Consume the latest absolute count; return the wheel rate estimate [rad/s]."""


class FiniteDifference:
    """ω̂ = 2π (n_k − n_{k−1}) / (N dt)."""

    __slots__ = ("_k", "_last", "rate")

    def __init__(self, counts_per_rev: int, count0: int = 0, rate0: float = 0.0) -> None:
        self._k = 2.0 * math.pi / counts_per_rev
        self._last = count0
        self.rate = rate0

    def update(self, count: int, dt: float, accel: float = 0.0) -> float:
        if dt > 0.0:
            self.rate = (count - self._last) * self._k / dt
        self._last = count
        return self.rate


class TrackingLoop:
    """Second-order angle tracking loop with optional acceleration feed-forward (see module)."""

    __slots__ = ("_alpha", "_beta_dt", "_dt", "_k", "_offset", "_wn", "angle", "rate")

    def __init__(self, counts_per_rev: int, bandwidth_hz: float, count0: int = 0,
                 rate0: float = 0.0) -> None:
        self._wn = 2.0 * math.pi * bandwidth_hz
        self._dt = 0.0
        self._alpha = self._beta_dt = 0.0
        self._k = 2.0 * math.pi / counts_per_rev
        # An incremental encoder floors the angle: the true angle lies in [n, n+1) counts,
        # so the unbiased measurement is the middle of the count.
        self._offset = 0.5 * self._k
        self.angle = count0 * self._k + self._offset
        self.rate = rate0

    def update(self, count: int, dt: float, accel: float = 0.0) -> float:
        if dt <= 0.0:
            return self.rate
        if dt != self._dt:
            z = math.exp(-self._wn * dt)
            self._dt, self._alpha, self._beta_dt = dt, 1.0 - z * z, (1.0 - z) ** 2 / dt
        pred = self.angle + (self.rate + 0.5 * accel * dt) * dt
        err = count * self._k + self._offset - pred
        self.angle = pred + self._alpha * err
        self.rate += accel * dt + self._beta_dt * err
        return self.rate


def make_estimator(kind: str, counts_per_rev: int, bandwidth_hz: float, count0: int = 0,
                   rate0: float = 0.0) -> FiniteDifference | TrackingLoop:
    """The estimator named ``kind`` (``finite_difference`` or ``tracking_loop``)."""
    if kind == FINITE_DIFFERENCE:
        return FiniteDifference(counts_per_rev, count0, rate0)
    if kind == TRACKING_LOOP:
        return TrackingLoop(counts_per_rev, bandwidth_hz, count0, rate0)
    raise ValueError(f"velocity estimator must be {FINITE_DIFFERENCE!r} or {TRACKING_LOOP!r}, not {kind!r}")
