"""Disturbance models δ(t) = (force [N], yaw moment [N·m]) entering eq. (3): M̄V̇ + δ = B̄τ.

Each model gives ``value(t)`` for one instant and ``table(times)`` for many at once (numpy),
which the integrator uses to sample time-only disturbances on its grid in one vectorised call.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from plant_emulator.settings import setting

if TYPE_CHECKING:  # numpy is imported where it is used: a process that never samples a table starts without it
    import numpy as np


class Disturbance(Protocol):
    def value(self, t: float) -> tuple[float, float]:
        """δ(t) [N, N·m]."""

    def table(self, times: np.ndarray) -> np.ndarray:
        """δ at each time, shape (n, 2)."""


class Zero:
    """No disturbance."""

    def value(self, t: float) -> tuple[float, float]:
        return 0.0, 0.0

    def table(self, times: np.ndarray) -> np.ndarray:
        import numpy as np

        return np.zeros((len(times), 2))


class PaperDisturbance:
    """The paper's δ(t) = (√(1 + sin² t), cos 3t + 2 sin 4t)."""

    def value(self, t: float) -> tuple[float, float]:
        s = math.sin(t)
        return math.sqrt(1.0 + s * s), math.cos(3.0 * t) + 2.0 * math.sin(4.0 * t)

    def table(self, times: np.ndarray) -> np.ndarray:
        import numpy as np

        t = np.asarray(times, dtype=float)
        return np.column_stack((np.sqrt(1.0 + np.sin(t) ** 2), np.cos(3 * t) + 2 * np.sin(4 * t)))


class Constant:
    """δ = (force, moment), constant."""

    def __init__(self, force: float, moment: float) -> None:
        self.force, self.moment = force, moment

    def value(self, t: float) -> tuple[float, float]:
        return self.force, self.moment

    def table(self, times: np.ndarray) -> np.ndarray:
        import numpy as np

        return np.tile([self.force, self.moment], (len(times), 1)).astype(float)


class Sinusoids:
    """Σ_i a_i sin(2π f_i t + φ_i) per channel; ``terms`` = [(channel 0|1, a, f [Hz], φ [rad])]."""

    def __init__(self, terms: Sequence[tuple[int, float, float, float]]) -> None:
        self.terms = [(int(c), float(a), float(f), float(p)) for c, a, f, p in terms]

    def value(self, t: float) -> tuple[float, float]:
        out = [0.0, 0.0]
        for c, a, f, p in self.terms:
            out[c] += a * math.sin(2.0 * math.pi * f * t + p)
        return out[0], out[1]

    def table(self, times: np.ndarray) -> np.ndarray:
        import numpy as np

        out = np.zeros((len(times), 2))
        for c, a, f, p in self.terms:
            out[:, c] += a * np.sin(2.0 * np.pi * f * np.asarray(times) + p)
        return out


class RandomWalk:
    """Seeded Wiener process per channel, σ [N/√s, N·m/√s], sampled every ``step`` [s] over
    ``duration`` [s] and linearly interpolated (deterministic for a seed); held after the end."""

    def __init__(self, sigma: tuple[float, float], seed: int, duration: float,
                 step: float = 0.01) -> None:
        import numpy as np

        rng = np.random.default_rng(seed)
        n = math.ceil(duration / step) + 2
        incr = rng.standard_normal((n, 2)) * np.asarray(sigma) * math.sqrt(step)
        incr[0] = 0.0
        self.grid = np.arange(n) * step
        self.path = np.cumsum(incr, axis=0)
        self._step = step

    def value(self, t: float) -> tuple[float, float]:
        i = min(max(int(t / self._step), 0), len(self.grid) - 2)
        w = min(max((t - self.grid[i]) / self._step, 0.0), 1.0)
        p0, p1 = self.path[i], self.path[i + 1]
        return float(p0[0] + w * (p1[0] - p0[0])), float(p0[1] + w * (p1[1] - p0[1]))

    def table(self, times: np.ndarray) -> np.ndarray:
        import numpy as np

        return np.column_stack([np.interp(times, self.grid, self.path[:, c]) for c in (0, 1)])


class StepPush:
    """A push of (force, moment) held from ``start`` [s] for ``length`` [s]."""

    def __init__(self, force: float, moment: float, start: float, length: float) -> None:
        self.force, self.moment, self.start, self.end = force, moment, start, start + length

    def value(self, t: float) -> tuple[float, float]:
        if self.start <= t < self.end:
            return self.force, self.moment
        return 0.0, 0.0

    def table(self, times: np.ndarray) -> np.ndarray:
        import numpy as np

        on = ((np.asarray(times) >= self.start) & (np.asarray(times) < self.end)).astype(float)
        return np.column_stack((on * self.force, on * self.moment))


class Sum:
    """The sum of several disturbances."""

    def __init__(self, components: Sequence[Disturbance]) -> None:
        self.components = list(components)

    def value(self, t: float) -> tuple[float, float]:
        f = m = 0.0
        for p in self.components:
            a, b = p.value(t)
            f += a
            m += b
        return f, m

    def table(self, times: np.ndarray) -> np.ndarray:
        import numpy as np

        out = np.zeros((len(times), 2))
        for p in self.components:
            out += p.table(times)
        return out


KINDS = ("none", "paper", "constant", "sinusoids", "random_walk", "step")


@dataclass(frozen=True)
class DisturbanceConfig:
    """One disturbance component of a scenario (several may be listed; they add)."""

    kind: str = setting("paper", "model of δ(t)", choices=KINDS)
    force: float = setting(0.0, "constant/step: force component [N]", -1e4, 1e4)
    moment: float = setting(0.0, "constant/step: yaw-moment component [N·m]", -1e4, 1e4)
    start: float = setting(0.0, "step: start time [s]", 0.0, 1e6)
    length: float = setting(1.0, "step: duration [s]", 0.0, 1e6)
    sigma: tuple[float, float] = setting((0.5, 0.5), "random walk: intensity per channel "
                                         "[N/√s, N·m/√s]", 0.0, 1e4, length=2)
    seed: int = setting(1, "random walk: seed", 0, 2**32 - 1)
    terms: tuple = setting((), "sinusoids: list of [channel (0 force, 1 moment), amplitude, "
                           "frequency Hz, phase rad]")


def build_disturbance(components: Sequence[DisturbanceConfig], duration: float) -> Disturbance:
    """The scenario's total disturbance δ(t) from its components."""
    models: list[Disturbance] = []
    for p in components:
        if p.kind == "paper":
            models.append(PaperDisturbance())
        elif p.kind == "constant":
            models.append(Constant(p.force, p.moment))
        elif p.kind == "sinusoids":
            models.append(Sinusoids(p.terms))
        elif p.kind == "random_walk":
            models.append(RandomWalk(p.sigma, p.seed, duration))
        elif p.kind == "step":
            models.append(StepPush(p.force, p.moment, p.start, p.length))
    if not models:
        return Zero()
    return models[0] if len(models) == 1 else Sum(models)
