"""Analysis: the timing story of a run or of any CAN log (``wmr-hil analyze``, ``plot``, ``export``).

- :mod:`~tools.analysis.analyze` — the commands.
- ``formats/`` — one reader a log format (candump, Vector ASC and BLF, MCAP), behind one registry.
- :mod:`~tools.analysis.wire` — what the wire tells, per interface, in fixed memory.
- :mod:`~tools.analysis.timing` — timing, jitter, latency, quantisation, bus load of a run.
- :mod:`~tools.analysis.run` — a run's MCAP read once into the accumulators.
- :mod:`~tools.analysis.series` — a run's time series as a ``SimulationResult`` (metrics, figures).
- :mod:`~tools.analysis.histogram` — streaming percentiles in fixed memory.
- :mod:`~tools.analysis.timeline` — the per-window timeline (Parquet and PNG).
- :mod:`~tools.analysis.export` — a run's frames as candump / ASC / BLF.
- :mod:`~tools.analysis.synthlog` — synthetic bus traffic with known truth, for tests and benchmarks.

May import: ``tools.scenario``, ``tools.command``, ``tools.tracking``, and the project's packages.
"""
