"""Incremental wheel encoder: angle → integer count."""

from __future__ import annotations

import math
import random


class IncrementalEncoder:
    """count = ⌊φ N / 2π⌋ (+ optional integer count noise); N increments per revolution."""

    __slots__ = ("_noise", "_rng", "_scale", "counts_per_rev")

    def __init__(self, counts_per_rev: int, noise_counts: float = 0.0, seed: int = 0) -> None:
        if counts_per_rev < 1:
            raise ValueError("encoder counts_per_rev must be >= 1")
        self.counts_per_rev = counts_per_rev
        self._scale = counts_per_rev / (2.0 * math.pi)
        self._noise = noise_counts
        self._rng = random.Random(seed)

    def count(self, angle: float) -> int:
        """Latched count for the wheel angle ``angle`` [rad]."""
        n = math.floor(angle * self._scale)
        if self._noise > 0.0:
            n += round(self._rng.gauss(0.0, self._noise))
        return n
