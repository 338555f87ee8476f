"""In-process closed loop: the controller of ``controller/`` on the plant of ``plant_emulator/``.

* continuous: the controller runs at every integrator step on the exact state;
* digital: the controller samples at ``sample_rate`` on encoder counts (odometry + wheel-rate
  estimator), its torque is quantised, saturated, held (ZOH) and applied after
  ``actuation_delay``.

Errors in the recorded series are the *true* posture errors (plant pose vs reference), which is
what tracking quality means; the controller itself only sees what its sensors give it.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np

from controller.digital_step import DigitalControlStep
from controller.posture import posture_error
from controller.quantisation import quantise
from controller.reference_config import build_reference
from controller.tracking_controller import TrackingController
from plant_emulator.disturbances import build_disturbance
from plant_emulator.encoder import IncrementalEncoder
from plant_emulator.robot import RobotPlant
from tools.scenario import Scenario

COLUMNS = ("t", "x", "y", "theta", "v", "omega", "x_r", "y_r", "theta_r", "e1", "e2", "e3",
           "k1", "k2", "k3", "v_c", "omega_c", "f1", "f2", "delta1", "delta2",
           "tau_r_cmd", "tau_l_cmd", "tau_r", "tau_l", "v_est", "omega_est")


@dataclass
class SimulationResult:
    """Time series of a run, one row per recorded sample; columns named by ``COLUMNS``."""

    scenario: Scenario
    data: np.ndarray
    wall_time_s: float = 0.0

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[:, COLUMNS.index(name)]


def run_simulation(scenario: Scenario, gaps: tuple[tuple[float, float], ...] = ()) -> SimulationResult:
    """Run ``scenario`` in the mode its ``simulation.mode`` names. ``gaps`` (digital only): (start,
    length) [s] intervals without samples, predicted through as the firmware does (docs/supervision.md)."""
    import time

    start = time.perf_counter()
    if scenario.simulation.mode == "continuous":
        rows = _run_continuous(scenario)
    else:
        rows = _run_digital(scenario, gaps)
    data = np.array(rows, dtype=float)
    return SimulationResult(scenario, data, time.perf_counter() - start)


def _build(scenario: Scenario, delay_samples: int = 0):
    sim = scenario.simulation
    ref = build_reference(scenario.reference)
    dist = build_disturbance(scenario.disturbance, sim.duration + 1.0)
    plant = RobotPlant(scenario.robot, scenario.initial, dist, sim.integrator_step)
    ctrl = TrackingController(scenario.controller, scenario.model, delay_samples)
    return sim, ref, dist, plant, ctrl


def _row(t, plant, r, out, delta, tau_cmd, tau):
    e1, e2, e3 = posture_error(r.x, r.y, r.theta, plant.x, plant.y, plant.theta)
    return (t, plant.x, plant.y, plant.theta, plant.v, plant.omega, r.x, r.y, r.theta, e1, e2, e3,
            out.k1, out.k2, out.k3, out.v_c, out.omega_c, out.f1, out.f2, delta[0], delta[1],
            tau_cmd[0], tau_cmd[1], tau[0], tau[1], out.v, out.omega)


def _run_continuous(scenario: Scenario) -> list[tuple]:
    sim, ref, dist, plant, ctrl = _build(scenario)
    h = sim.integrator_step
    n = round(sim.duration / h)
    ctrl.start(plant.v, plant.omega)
    rows = []
    every = sim.record_every
    for k in range(n + 1):
        t = k * h
        r = ref.sample(t)
        out = ctrl.compute(r, plant.x, plant.y, plant.theta, plant.v, plant.omega)
        tau = (out.tau_r, out.tau_l)
        if k % every == 0:
            rows.append(_row(t, plant, r, out, dist.value(t), tau, tau))
        if k == n:
            break
        ctrl.advance(out, out.tau_r, out.tau_l, h)
        plant.advance(out.tau_r, out.tau_l, h)
    return rows


def _run_digital(scenario: Scenario, gaps: tuple[tuple[float, float], ...] = ()) -> list[tuple]:
    """The firmware's own control step (``controller.digital_step``) on the plant's encoders."""
    period = 1.0 / scenario.simulation.sample_rate
    # the controller knows the actuation pipeline in whole samples (as the firmware knows that
    # its RPDOs are synchronous); a fractional remainder stays unmodelled
    delay_samples = int(scenario.simulation.actuation_delay / period + 1e-9)
    sim, ref, dist, plant, _ = _build(scenario)
    n = round(sim.duration * sim.sample_rate)
    enc = IncrementalEncoder(sim.counts_per_rev)
    phi_r, phi_l = plant.wheel_angles()
    step = DigitalControlStep(scenario.controller, scenario.model, ref, sim.counts_per_rev, period,
                              scenario.initial.pose, (enc.count(phi_r), enc.count(phi_l)),
                              delay_samples=delay_samples)
    quantum, limit, delay = sim.torque_quantum, sim.torque_limit, sim.actuation_delay
    pending: collections.deque[tuple[float, float, float]] = collections.deque()
    applied = (0.0, 0.0)
    rows = []
    every = sim.record_every
    k_sample = 0  # the last sample taken (not predicted)
    for k in range(n + 1):
        t = k * period
        if k > 0 and any(t0 <= t < t0 + length for t0, length in gaps):
            step.predict()
        elif k > 0:
            phi_r, phi_l = plant.wheel_angles()
            step.measure(*step.counts(enc.count(phi_r), enc.count(phi_l)), t, (k - k_sample) * period)
            k_sample = k
        out = step.control(step.state)
        if not (math.isfinite(out.tau_r) and math.isfinite(out.tau_l)):
            raise FloatingPointError(f"controller produced a non-finite torque at t = {t:.6f} s")
        tq = (quantise(out.tau_r, quantum, limit), quantise(out.tau_l, quantum, limit))
        step.advance(out, tq[0], tq[1])
        if k % every == 0:
            rows.append(_row(t, plant, step.reference(), out, dist.value(t), (out.tau_r, out.tau_l), tq))
        if k == n:
            break
        pending.append((t + delay, tq[0], tq[1]))
        t_end = t + period
        now = t
        while pending and pending[0][0] < t_end - 1e-12:
            t_apply, a_r, a_l = pending.popleft()
            if t_apply > now:
                plant.advance(applied[0], applied[1], t_apply - now)
                now = t_apply
            applied = (a_r, a_l)
        plant.advance(applied[0], applied[1], t_end - now)
        plant.t = t_end  # keep the plant clock on the sample grid (no round-off drift)
    return rows
