"""Configuration of the reference trajectory and its construction."""

from __future__ import annotations

from dataclasses import dataclass

from controller.reference import Circle, Lemniscate, StraightLine, Trajectory, WaypointSpline
from controller.settings import setting

KINDS = ("circle", "line", "lemniscate", "waypoints")


@dataclass(frozen=True)
class ReferenceConfig:
    """Which reference q_r(t) to track, and its parameters."""

    kind: str = setting("circle", "reference trajectory", choices=KINDS)
    v: float = setting(1.0, "circle/line: reference speed v_r [m/s]", -100.0, 100.0)
    omega: float = setting(1.0, "circle: reference turn rate ω_r [rad/s]", -100.0, 100.0)
    start: tuple[float, float, float] = setting(
        (0.0, 0.0, 0.0), "circle/line: start pose (X_r, Y_r, θ_r) [m, m, rad]; the paper does "
        "not give it", -1e6, 1e6, length=3)
    amplitude: float = setting(2.0, "lemniscate: half-width A [m]", 1e-3, 1e4)
    angular_rate: float = setting(0.25, "lemniscate: Ω [rad/s] (period 2π/Ω)", 1e-4, 100.0)
    centre: tuple[float, float] = setting((0.0, 0.0), "lemniscate: centre [m]", -1e6, 1e6, length=2)
    waypoints: tuple = setting(((0.0, 0.0), (2.0, 1.0), (4.0, 0.0), (2.0, -1.0)),
                               "waypoints: list of [X, Y] [m], at least 3")
    speed: float = setting(0.5, "waypoints: mean speed along the chords [m/s]", 1e-3, 100.0)
    closed: bool = setting(True, "waypoints: loop back to the first waypoint")


def build_reference(cfg: ReferenceConfig) -> Trajectory:
    """The trajectory object for ``cfg``."""
    if cfg.kind == "circle":
        return Circle(cfg.v, cfg.omega, *cfg.start)
    if cfg.kind == "line":
        return StraightLine(cfg.v, *cfg.start)
    if cfg.kind == "lemniscate":
        return Lemniscate(cfg.amplitude, cfg.angular_rate, *cfg.centre)
    return WaypointSpline([tuple(p) for p in cfg.waypoints], cfg.speed, cfg.closed)
