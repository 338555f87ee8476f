"""Wheel drivetrains: DC motor behind a torque-mode drive, gearbox, friction.

Per wheel, with the drive's current (torque) loop modelled as a first-order lag:
    τ_cmd,wheel = N K_t i_cmd, |i_cmd| ≤ I_max                  (current limit)
    τ̇_m = (τ_cmd − τ_m) / T_lag                                 (torque-loop lag; T_lag = 0: none)
    τ_wheel = τ_m − b φ̇ − c tanh(φ̇ / ω_s)                       (viscous + Coulomb friction)
with N the gear ratio, K_t the motor torque constant [N·m/A], φ̇ the wheel rate [rad/s].
Coulomb friction is smoothed over ω_s so that RK4 stays accurate through zero speed.
The paper's behaviour is the default: no lag, no friction, a limit far above what it uses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from plant_emulator.settings import setting


@dataclass(frozen=True)
class MotorParameters:
    """One wheel's motor, gearbox and friction (both wheels are alike)."""

    torque_constant: float = setting(0.1, "K_t, motor torque constant [N·m/A]", 1e-6, 100.0)
    winding_resistance: float = setting(1.0, "winding resistance [Ω] (for the copper-loss log)", 0.0, 1e4)
    gear_ratio: float = setting(1.0, "N, motor revolutions per wheel revolution", 1e-3, 1e4)
    current_limit: float = setting(1000.0, "I_max, drive current limit [A]", 1e-6, 1e6)
    torque_lag: float = setting(0.0, "T_lag, time constant of the drive's torque loop [s]", 0.0, 1.0)
    viscous_friction: float = setting(0.0, "b, viscous friction at the wheel [N·m·s/rad]", 0.0, 1e3)
    coulomb_friction: float = setting(0.0, "c, Coulomb friction at the wheel [N·m]", 0.0, 1e3)
    coulomb_smoothing: float = setting(0.01, "ω_s, speed over which Coulomb friction builds up [rad/s]",
                                       1e-6, 10.0)

    @property
    def torque_limit(self) -> float:
        """Largest wheel torque the current limit allows [N·m]."""
        return self.gear_ratio * self.torque_constant * self.current_limit

    @property
    def is_ideal(self) -> bool:
        """No lag and no friction: wheel torque equals the (limited) command."""
        return self.torque_lag == 0.0 and self.viscous_friction == 0.0 and self.coulomb_friction == 0.0


class Drivetrain:
    """Both wheels' motors. Commands are held over an interval; ``wheel_torques`` gives the
    torque at the wheels at time s into it for given wheel rates (for the integrator's stages)."""

    __slots__ = (
        "_b",
        "_c",
        "_lag",
        "_ws",
        "cmd_l",
        "cmd_r",
        "limit",
        "p",
        "saturated",
        "tau_l",
        "tau_r",
    )

    def __init__(self, params: MotorParameters) -> None:
        self.p = params
        self.limit = params.torque_limit
        self.cmd_r = self.cmd_l = 0.0   # limited commands [N·m at the wheel]
        self.tau_r = self.tau_l = 0.0   # motor (lagged) torques at the start of the interval
        self._lag = params.torque_lag
        self._b, self._c, self._ws = params.viscous_friction, params.coulomb_friction, params.coulomb_smoothing
        self.saturated = False

    def command(self, tau_r: float, tau_l: float) -> None:
        """New wheel-torque commands [N·m], clipped at the current limit."""
        lim = self.limit
        self.saturated = abs(tau_r) > lim or abs(tau_l) > lim
        self.cmd_r = max(-lim, min(lim, tau_r))
        self.cmd_l = max(-lim, min(lim, tau_l))
        if self._lag == 0.0:
            self.tau_r, self.tau_l = self.cmd_r, self.cmd_l

    def motor_torques(self, s: float) -> tuple[float, float]:
        """Motor torques at the wheel, s [s] into the interval (exact first-order response)."""
        if self._lag == 0.0:
            return self.cmd_r, self.cmd_l
        k = math.exp(-s / self._lag)
        return self.cmd_r + (self.tau_r - self.cmd_r) * k, self.cmd_l + (self.tau_l - self.cmd_l) * k

    def wheel_torques(self, s: float, rate_r: float, rate_l: float) -> tuple[float, float]:
        """Torque delivered to each wheel [N·m] at s into the interval, wheel rates in rad/s."""
        mr, ml = self.motor_torques(s)
        b, c, ws = self._b, self._c, self._ws
        if c:
            return mr - b * rate_r - c * math.tanh(rate_r / ws), ml - b * rate_l - c * math.tanh(rate_l / ws)
        return mr - b * rate_r, ml - b * rate_l

    def finish(self, duration: float) -> None:
        """Close an interval of ``duration`` [s]: the lag state moves on."""
        self.tau_r, self.tau_l = self.motor_torques(duration)

    def currents(self) -> tuple[float, float]:
        """Motor currents [A] now."""
        k = self.p.gear_ratio * self.p.torque_constant
        return self.tau_r / k, self.tau_l / k
