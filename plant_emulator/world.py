"""The emulated world: robot physics, the two wheel drivetrains and their encoders."""

from __future__ import annotations

from plant_emulator.disturbances import Disturbance
from plant_emulator.drivetrain import Drivetrain, MotorParameters
from plant_emulator.encoder import IncrementalEncoder
from plant_emulator.robot import InitialState, RobotParameters, RobotPlant


class World:
    """Physics time ``t`` [s] starts at 0; wheel torques are held between ``command`` calls.

    The encoder counts motor revolutions: wheel angle × gear ratio × increments per revolution.
    """

    def __init__(self, robot: RobotParameters, initial: InitialState, disturbance: Disturbance,
                 motor: MotorParameters, counts_per_rev: int, max_step: float, noise_counts: float = 0.0,
                 seed: int = 1) -> None:
        self.plant = RobotPlant(robot, initial, disturbance, max_step)
        self.drivetrain = Drivetrain(motor)
        self.gear = motor.gear_ratio
        self.encoders = (IncrementalEncoder(counts_per_rev, noise_counts, seed),
                         IncrementalEncoder(counts_per_rev, noise_counts, seed + 1))
        self.disturbance = disturbance

    @property
    def t(self) -> float:
        return self.plant.t

    def command(self, tau_r: float, tau_l: float) -> None:
        """Wheel-torque set-points [N·m] from the drives (held until the next call)."""
        self.drivetrain.command(tau_r, tau_l)

    def advance(self, duration: float) -> None:
        """Integrate ``duration`` [s] of physics."""
        if duration > 0.0:
            self.plant.advance_drivetrain(self.drivetrain, duration)

    def advance_to(self, t: float) -> None:
        self.advance(t - self.plant.t)

    def counts(self) -> tuple[int, int]:
        """Encoder counts (R, L) now (motor-side increments)."""
        phi_r, phi_l = self.plant.wheel_angles()
        return self.encoders[0].count(phi_r * self.gear), self.encoders[1].count(phi_l * self.gear)

    def applied_torques(self) -> tuple[float, float]:
        """Wheel torques delivered now, after lag and friction [N·m]."""
        rate_r, rate_l = self.plant.wheel_rates()
        return self.drivetrain.wheel_torques(0.0, rate_r, rate_l)
