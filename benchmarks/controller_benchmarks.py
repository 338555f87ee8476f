"""Controller-core benchmarks (issue: controller core). Prints a JSON report.

1. One controller step (posture error, Kanayama, observer, torque law, gain update) in µs,
   p50/p99: the plain-float implementation of ``controller/`` vs the same equations on numpy
   arrays (checked to give the same torques before timing).
2. The in-process digital simulation of the 20 s paper scenario at 1 kHz with 4 RK4 sub-steps
   per sample: real-time factor.
3. Tracking floor in digital mode: rms |e| over the last 10 s, finite-difference velocity vs
   the tracking-loop estimator.

    python benchmarks/controller_benchmarks.py [--json FILE]
"""

from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

_sys.path.insert(0, str(_Path(__file__).resolve().parent))

import argparse
import gc
import math
import statistics
import time

import numpy as np

from controller.config import ControllerConfig
from controller.model import RobotModel
from controller.reference import Circle
from controller.tracking_controller import TrackingController
from tools.scenario import Scenario, apply_override, scenario_from_dict
from tools.tracking.metrics import compute_metrics
from tools.tracking.simulation import run_simulation


class NumpyTrackingController:
    """The same step as ``TrackingController`` (fixed structure of the default config) on arrays."""

    def __init__(self, cfg: ControllerConfig, model: RobotModel) -> None:
        self.k = np.array(cfg.k_initial, dtype=float)
        self.k45 = np.array([cfg.k4, cfg.k5])
        self.lam = np.array(cfg.learning_rates)
        self.a = cfg.activation_a
        self.kmin, self.kmax = np.array(cfg.k_min), np.array(cfg.k_max)
        self.M = np.array([model.mass, model.inertia])
        self.p = np.array(cfg.observer_gain) / self.M
        r, b = model.wheel_radius, model.half_track
        self.B = np.array([[1.0, 1.0], [b, -b]]) / r
        self.Binv = np.linalg.inv(self.B)
        self.f = np.zeros(2)
        self.x_prev = np.zeros(2)
        self.u = np.zeros(2)
        self.dt = 0.0
        self.d = np.ones(2)

    def step(self, ref, pose: np.ndarray, vel: np.ndarray, dt: float) -> np.ndarray:
        th = pose[2]
        rot = np.array([[math.cos(th), math.sin(th)], [-math.sin(th), math.cos(th)]])
        e12 = rot @ (np.array([ref.x, ref.y]) - pose[:2])
        e3 = (ref.theta - th + math.pi) % (2 * math.pi) - math.pi
        k1, k2, k3 = self.k
        vc = np.array([k1 * e12[0] + ref.v * math.cos(e3),
                       ref.omega + ref.v * (k2 * e12[1] + k3 * math.sin(e3))])
        eta = vel - vc
        if self.dt > 0:
            f = self.d * self.f + (1 - self.d) * (self.u - self.M * (vel - self.x_prev) / self.dt)
        else:
            f = self.f
        u = -self.k45[0] * eta - self.k45[1] * np.sign(eta) + np.array([e12[0], math.sin(e3) / k2]) + f
        tau = self.Binv @ u
        self.f, self.x_prev, self.u = f, vel, self.B @ tau
        if dt != self.dt:
            self.dt, self.d = dt, np.exp(-self.p * dt)
        g = 1.0 / np.cosh(self.a * vel) ** 2
        rates = self.lam * np.array([-e12[0] ** 2 * g[0], -e12[1] ** 2 * g[1],
                                     e12[1] * math.sin(e3) * ref.v * g[1]])
        self.k = np.clip(self.k + rates * dt, self.kmin, self.kmax)
        return tau


def _inputs(n: int):
    """States along a recorded paper run, so the step sees realistic values."""
    res = run_simulation(scenario_from_dict({"simulation": {"duration": n / 1000.0}}))
    ref = Circle(1.0, 1.0)
    cols = [res[c].tolist() for c in ("t", "x", "y", "theta", "v_est", "omega_est")]
    return [(ref.sample(t), (x, y, th), (v, w)) for t, x, y, th, v, w in zip(*cols)]


def _percentiles(samples_ns: list[int]) -> dict:
    us = sorted(s / 1000.0 for s in samples_ns)
    return {"p50_us": us[len(us) // 2], "p99_us": us[int(len(us) * 0.99)], "mean_us": statistics.fmean(us)}


def bench_step(n: int = 20000) -> dict:
    cfg, model = ControllerConfig(), RobotModel()
    inputs = _inputs(n)
    plain = TrackingController(cfg, model)
    vec = NumpyTrackingController(cfg, model)
    for ref, pose, vel in inputs[:2000]:  # same equations, same torques
        out = plain.compute(ref, *pose, *vel)
        plain.advance(out, out.tau_r, out.tau_l, 1e-3)
        tau = vec.step(ref, np.array(pose), np.array(vel), 1e-3)
        assert abs(tau[0] - out.tau_r) < 1e-9 and abs(tau[1] - out.tau_l) < 1e-9, (tau, out)
    result = {}
    for name in ("plain_floats", "numpy"):
        plain_ctrl = name == "plain_floats"
        ctrl = TrackingController(cfg, model) if plain_ctrl else NumpyTrackingController(cfg, model)
        arrays = [(r, np.array(p), np.array(v)) for r, p, v in inputs] if name == "numpy" else None
        times = []
        gc.disable()
        clock = time.perf_counter_ns
        if name == "plain_floats":
            for ref, pose, vel in inputs:
                t0 = clock()
                out = ctrl.compute(ref, pose[0], pose[1], pose[2], vel[0], vel[1])
                ctrl.advance(out, out.tau_r, out.tau_l, 1e-3)
                times.append(clock() - t0)
        else:
            for ref, pose, vel in arrays:
                t0 = clock()
                ctrl.step(ref, pose, vel, 1e-3)
                times.append(clock() - t0)
        gc.enable()
        result[name] = _percentiles(times)
    return result


def bench_simulation(repeats: int = 3) -> dict:
    sc = Scenario()
    walls = [run_simulation(sc).wall_time_s for _ in range(repeats)]
    best = min(walls)
    return {"duration_s": sc.simulation.duration, "wall_s_best": best, "wall_s_all": walls,
            "real_time_factor": sc.simulation.duration / best}


def bench_floor() -> dict:
    out = {}
    for est in ("finite_difference", "tracking_loop"):
        data: dict = {}
        apply_override(data, f"controller.velocity_estimator='{est}'")
        m = compute_metrics(run_simulation(scenario_from_dict(data)))
        out[est] = {"rms_error_last10s": m["rms_error_last10s"],
                    "observer_rms_vs_delta": m["observer_rms_vs_delta"]}
    out["ratio"] = out["finite_difference"]["rms_error_last10s"] / out["tracking_loop"]["rms_error_last10s"]
    return out


from report import emit  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="also write the report here")
    args = ap.parse_args()
    report = {"controller_step": bench_step(), "digital_simulation": bench_simulation(),
              "tracking_floor": bench_floor(),
              "targets": {"step_p99_us": 25.0, "real_time_factor": 40.0, "floor_ratio": 3.0}}
    emit(report, args.json)


if __name__ == "__main__":
    main()
