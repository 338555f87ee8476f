"""Uniform quantisation with saturation, as a drive's fixed-point set-point applies it."""

from __future__ import annotations


def quantise(value: float, quantum: float, limit: float) -> float:
    """Clip ``value`` to ±limit, then round to the nearest multiple of ``quantum`` (0: none)."""
    if value > limit:
        value = limit
    elif value < -limit:
        value = -limit
    if quantum > 0.0:
        return round(value / quantum) * quantum
    return value
