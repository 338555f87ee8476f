"""Online single-neuron gain tuning of k1, k2, k3 (section "Online control gain estimation").

Printed rules, Euler step T:
    k̇1 = −λ1 e1² ġ(v),  k̇2 = −λ2 e2² ġ(ω),  k̇3 = λ3 e2 sin e3 v_r ġ(ω),
    ġ(x) = 4 e^{−2ax} / (e^{−2ax} + 1)² = sech²(ax) > 0.
The printed activation g(x) = −tanh(ax)/a has derivative −sech²(ax): ``gain_sign = "gradient"``
flips the three rates to be consistent with it. After every step each gain is projected onto
[k_min, k_max] (nothing in the printed rules keeps them positive; 1/k2 appears in eq. (12)).
"""

from __future__ import annotations

import math

SIGN_PRINTED = "printed"
SIGN_GRADIENT = "gradient"


def activation_slope(x: float, a: float) -> float:
    """ġ(x) = 4 e^{−2ax}/(e^{−2ax} + 1)² = sech²(ax), written overflow-free."""
    c = math.cosh(min(abs(a * x), 350.0))
    return 1.0 / (c * c)


def gain_rates(e1: float, e2: float, e3: float, v_r: float, v_in: float, omega_in: float,
               lambdas: tuple[float, float, float], a: float,
               sign: float = 1.0) -> tuple[float, float, float]:
    """(k̇1, k̇2, k̇3) [1/s², 1/(m·s²)…] of the printed rules; ``sign`` = −1 flips them.

    ``v_in``, ``omega_in`` are the velocities fed to ġ: the measured V (the paper's ġ(v), ġ(ω))
    or the commanded V_c, by setting.
    """
    gv = activation_slope(v_in, a)
    gw = activation_slope(omega_in, a)
    l1, l2, l3 = lambdas
    return (-sign * l1 * e1 * e1 * gv, -sign * l2 * e2 * e2 * gw,
            sign * l3 * e2 * math.sin(e3) * v_r * gw)


def project(value: float, lo: float, hi: float) -> float:
    """Projection onto [lo, hi]."""
    return lo if value < lo else hi if value > hi else value


class GainTuner:
    """State k = (k1, k2, k3) and its projected Euler update k' = Π(k + k̇ T)."""

    __slots__ = ("a", "adaptive", "bounds", "k1", "k2", "k3", "lambdas", "sign")

    def __init__(self, k_initial: tuple[float, float, float],
                 lambdas: tuple[float, float, float], a: float,
                 bounds: tuple[tuple[float, float], tuple[float, float], tuple[float, float]],
                 sign: str = SIGN_PRINTED, adaptive: bool = True) -> None:
        if sign not in (SIGN_PRINTED, SIGN_GRADIENT):
            raise ValueError(f"gain sign must be {SIGN_PRINTED!r} or {SIGN_GRADIENT!r}, not {sign!r}")
        self.bounds = bounds
        self.k1, self.k2, self.k3 = (project(k, lo, hi) for k, (lo, hi) in zip(k_initial, bounds))
        self.lambdas, self.a = lambdas, a
        self.sign = 1.0 if sign == SIGN_PRINTED else -1.0
        self.adaptive = adaptive

    def update(self, e1: float, e2: float, e3: float, v_r: float, v_in: float,
               omega_in: float, dt: float) -> None:
        """One Euler step of length ``dt`` [s], then projection; no-op for fixed gains."""
        if not self.adaptive:
            return
        d1, d2, d3 = gain_rates(e1, e2, e3, v_r, v_in, omega_in, self.lambdas, self.a, self.sign)
        (lo1, hi1), (lo2, hi2), (lo3, hi3) = self.bounds
        self.k1 = project(self.k1 + d1 * dt, lo1, hi1)
        self.k2 = project(self.k2 + d2 * dt, lo2, hi2)
        self.k3 = project(self.k3 + d3 * dt, lo3, hi3)
