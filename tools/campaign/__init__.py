"""Campaigns: many bench cases over a grid of parameters, seeds and faults, each with a verdict.

- :mod:`~tools.campaign.commands` — ``wmr-hil campaign FILE.toml`` and its options.
- :mod:`~tools.campaign.file` — the campaign file: grid, seeds, cases, criteria, searches.
- :mod:`~tools.campaign.paths` — which dotted keys of a summary hold numbers (for criteria).
- :mod:`~tools.campaign.run` — one case in a worker process, its verdict, resume.
- :mod:`~tools.campaign.worker` — the worker process that runs cases one after another.
- :mod:`~tools.campaign.executors` — a local pool, or Ray tasks.
- :mod:`~tools.campaign.search` — ``[[search]]``: the boundary of one key.
- :mod:`~tools.campaign.outputs`, :mod:`~tools.campaign.report` — JUnit, Parquet/CSV, HTML.
- :mod:`~tools.campaign.pytest_plugin` — the ``hil`` pytest fixture (entry point ``pytest11``).

May import: ``tools.scenario``, ``tools.command``, ``tools.bench``, ``tools.judge``, ``tools.tracking``, and the MCAP
reader of ``tools.analysis`` (:mod:`tools.analysis.formats.mcap`).
"""
