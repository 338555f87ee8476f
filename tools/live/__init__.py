"""The live view: a Foxglove WebSocket server fed by the processes' live taps, and replay.

- :mod:`~tools.live.server` — the server and the bench's and processes' ends of it.
- :mod:`~tools.live.options` — its command-line options (every process parser takes them; no server code).
- :mod:`~tools.live.replay` — ``wmr-hil replay RUN.mcap``: a recorded run served as if live.
- :mod:`~tools.live.layout` — the Foxglove layout of ``docs/foxglove/``.
- :mod:`~tools.live.client` — a client that subscribes to every channel (tests, benchmarks).
- :mod:`~tools.live.screenshot` — the docs' screenshot of the layout on a real viewer.

May import: ``tools.scenario`` and the project's packages; no other wing.
"""
