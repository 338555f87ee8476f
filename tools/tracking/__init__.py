"""Tracking: how well the robot followed the reference (``wmr-hil simulate``, the metrics, figures).

- :mod:`~tools.tracking.simulation` — the closed loop in one process (no CAN).
- :mod:`~tools.tracking.metrics` — tracking metrics of a run (batch and streaming).
- :mod:`~tools.tracking.plots` — the paper's Figs. 3–6 as PNG.
- :mod:`~tools.tracking.variants` — named controller variants for comparisons.
- :mod:`~tools.tracking.table` — terminal tables of metrics.

May import: ``tools.scenario`` and the project's packages; no other wing.
"""
