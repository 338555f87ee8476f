"""Tracking metrics of a run (the ``metrics`` object of ``--json``)."""

from __future__ import annotations

import tempfile

import numpy as np

from tools.tracking.simulation import SimulationResult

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


class MetricsStream:
    """:func:`compute_metrics` over rows fed in blocks (``add``: (n, len(COLUMNS)) arrays in time
    order, as :class:`tools.analysis.series.TrackingJoin` hands them), for a run of any length in
    bounded memory: sums, extrema and the trapezoid integrals are carried from block to block;
    what is only known at the end (the second half, the last 10 s and 5 s of a run) is taken from
    a temporary file of 8 float64 per sample (t, |e|, F̂, δ, V̇_c, ω̇_c) read back once in blocks.
    V̇_c is ``np.gradient``'s: central differences, carried over block edges, one-sided at the ends.
    The same figures as ``compute_metrics`` up to the order of float summation."""

    def __init__(self, mass: float, inertia: float, read_block: int = 1 << 16) -> None:
        from tools.tracking.simulation import COLUMNS

        self.mass, self.inertia, self.read_block = mass, inertia, read_block
        self.col = {name: i for i, name in enumerate(COLUMNS)}
        self.n = 0
        self.iae = np.zeros(3)
        self.last: np.ndarray | None = None    # the last row seen
        self.settle_t = 0.0
        self.max_tau = 0.0
        self.min_gains = np.full(3, np.inf)
        self._carry = np.zeros((0, len(COLUMNS)))   # the last rows: the next block's gradient needs them
        self._file = tempfile.TemporaryFile()

    def add(self, rows: np.ndarray) -> None:
        if not len(rows):
            return
        c = self.col
        e = rows[:, [c["e1"], c["e2"], c["e3"]]]
        norm = np.linalg.norm(e, axis=1)
        t = rows[:, c["t"]]
        if self.last is not None:   # the trapezoid between the previous block's last row and this one's first
            t, e = np.concatenate(([self.last[c["t"]]], t)), np.vstack((np.abs(self.last[[c["e1"], c["e2"], c["e3"]]]),
                                                                         np.abs(e)))
        else:
            e = np.abs(e)
        for i in range(3):
            self.iae[i] += _integrate(e[:, i], t)
        above = np.nonzero(norm >= SETTLING_THRESHOLD)[0]
        if len(above):
            self.settle_t = float(rows[above[-1], c["t"]])
        self.max_tau = max(self.max_tau, float(np.max(np.abs(rows[:, [c["tau_r"], c["tau_l"]]]))))
        self.min_gains = np.minimum(self.min_gains, rows[:, [c["k1"], c["k2"], c["k3"]]].min(axis=0))
        self.last = rows[-1].copy()
        self.n += len(rows)
        block = np.vstack((self._carry, rows))
        if len(block) >= 2:
            self._write(block, len(self._carry) - 1 if len(self._carry) else 0, len(block) - 1)
            self._carry = block[-2:]
        else:
            self._carry = block

    def _write(self, block: np.ndarray, lo: int, hi: int) -> None:
        """Rows ``block[lo:hi]`` to the file, their V̇_c and ω̇_c from ``np.gradient`` over the block."""
        c = self.col
        t = block[:, c["t"]]
        dv = np.gradient(block[:, c["v_c"]], t)
        dw = np.gradient(block[:, c["omega_c"]], t)
        e = block[:, [c["e1"], c["e2"], c["e3"]]]
        out = np.column_stack((t, np.linalg.norm(e, axis=1), block[:, c["f1"]], block[:, c["f2"]],
                               block[:, c["delta1"]], block[:, c["delta2"]], dv, dw))[lo:hi]
        self._file.write(np.ascontiguousarray(out).tobytes())

    def finish(self) -> dict:
        """The ``compute_metrics`` dict; ValueError if no row was added."""
        if self.last is None:
            raise ValueError("no controller sample of the run matches a plant truth record")
        if len(self._carry) >= 2:
            self._write(self._carry, len(self._carry) - 1, len(self._carry))
        else:   # one row: no derivative (compute_metrics: F = δ)
            r, c = self._carry[0], self.col
            e = r[[c["e1"], c["e2"], c["e3"]]]
            self._file.write(np.array([r[c["t"]], np.linalg.norm(e), r[c["f1"]], r[c["f2"]], r[c["delta1"]],
                                       r[c["delta2"]], 0.0, 0.0]).tobytes())
        c, last = self.col, self.last
        t_end = float(last[c["t"]])
        half_from, last10_from, last5_from = t_end / 2, max(t_end - 10.0, 0.0), t_end - 5.0
        sums = np.zeros(7)   # n_half, |e|² half, n_10, |e|² 10, (F̂−δ)² half ×2 … see below
        obs = np.zeros(4)
        max5 = -np.inf
        self._file.seek(0)
        with_gradient = self.n >= 3      # compute_metrics: F = δ for fewer than 3 samples
        while True:
            buf = self._file.read(self.read_block * 64)
            if not buf:
                break
            a = np.frombuffer(buf, np.float64).reshape(-1, 8)
            t, norm = a[:, 0], a[:, 1]
            f, d = a[:, 2:4], a[:, 4:6]
            total = d + (a[:, 6:8] * (self.mass, self.inertia) if with_gradient else 0.0)
            half, l10, l5 = t >= half_from, t >= last10_from, t >= last5_from
            sums[0] += half.sum()
            sums[1] += np.sum(norm[half] ** 2)
            sums[2] += l10.sum()
            sums[3] += np.sum(norm[l10] ** 2)
            obs[:2] += np.sum((f[half] - d[half]) ** 2, axis=0)
            obs[2:] += np.sum((f[half] - total[half]) ** 2, axis=0)
            if l5.any():
                max5 = max(max5, float(norm[l5].max()))
        self._file.close()
        e_last = last[[c["e1"], c["e2"], c["e3"]]]
        return {
            "iae": [float(x) for x in self.iae],
            "final_error_norm": float(np.linalg.norm(e_last)),
            "rms_error_tail": float(np.sqrt(sums[1] / sums[0])),
            "rms_error_last10s": float(np.sqrt(sums[3] / sums[2])),
            "max_error_last5s": max5,
            "settling_time_s": self.settle_t,
            "max_abs_torque_nm": self.max_tau,
            "final_gains": [float(last[c[k]]) for k in ("k1", "k2", "k3")],
            "min_gains": [float(x) for x in self.min_gains],
            "observer_rms_vs_delta": [float(np.sqrt(obs[i] / sums[0])) for i in range(2)],
            "observer_rms_vs_total": [float(np.sqrt(obs[2 + i] / sums[0])) for i in range(2)],
        }
