"""Tracking metrics of a run (the ``metrics`` object of ``--json``)."""

from __future__ import annotations

import numpy as np

from tools.simulation import SimulationResult

SETTLING_THRESHOLD = 0.01


def _integrate(values: np.ndarray, t: np.ndarray) -> float:
    return float(np.sum(0.5 * (values[1:] + values[:-1]) * np.diff(t))) if len(t) > 1 else 0.0


def total_disturbance(res: SimulationResult) -> np.ndarray:
    """F = M̄ V̇_c + δ (nominal M̄, V̇_c by central differences), shape (n, 2) [N, N·m]."""
    t = res["t"]
    model = res.scenario.model
    if len(t) < 3:
        return np.column_stack((res["delta1"], res["delta2"]))
    dvc = np.gradient(res["v_c"], t)
    dwc = np.gradient(res["omega_c"], t)
    return np.column_stack((model.mass * dvc + res["delta1"], model.inertia * dwc + res["delta2"]))


def compute_metrics(res: SimulationResult) -> dict:
    """Metrics of a run. |e| is the Euclidean norm of (e1 [m], e2 [m], e3 [rad]).

    iae: ∫|e_i| dt; final_error_norm: |e| at the end; rms_error_tail: rms |e| over the second
    half; rms_error_last10s: rms |e| over the last 10 s (or the whole run if shorter);
    settling_time_s: last time |e| >= 0.01 (0 if never); max_abs_torque_nm: largest applied
    wheel torque; final_gains: k1..k3 at the end; observer_rms_vs_delta / _vs_total: rms of
    F̂ − δ and F̂ − F per channel over the second half.
    """
    t = res["t"]
    e = np.column_stack((res["e1"], res["e2"], res["e3"]))
    norm = np.linalg.norm(e, axis=1)
    half = t >= t[-1] / 2
    last10 = t >= max(t[-1] - 10.0, 0.0)
    above = np.nonzero(norm >= SETTLING_THRESHOLD)[0]
    f_hat = np.column_stack((res["f1"], res["f2"]))
    delta = np.column_stack((res["delta1"], res["delta2"]))
    total = total_disturbance(res)
    return {
        "iae": [_integrate(np.abs(e[:, i]), t) for i in range(3)],
        "final_error_norm": float(norm[-1]),
        "rms_error_tail": float(np.sqrt(np.mean(norm[half] ** 2))),
        "rms_error_last10s": float(np.sqrt(np.mean(norm[last10] ** 2))),
        "max_error_last5s": float(np.max(norm[t >= t[-1] - 5.0])),
        "settling_time_s": float(t[above[-1]]) if len(above) else 0.0,
        "max_abs_torque_nm": float(np.max(np.abs(np.column_stack((res["tau_r"], res["tau_l"]))))),
        "final_gains": [float(res[k][-1]) for k in ("k1", "k2", "k3")],
        "min_gains": [float(np.min(res[k])) for k in ("k1", "k2", "k3")],
        "observer_rms_vs_delta": [float(np.sqrt(np.mean((f_hat[half, i] - delta[half, i]) ** 2)))
                                  for i in range(2)],
        "observer_rms_vs_total": [float(np.sqrt(np.mean((f_hat[half, i] - total[half, i]) ** 2)))
                                  for i in range(2)],
    }
