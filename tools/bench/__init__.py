"""The bench: a plant process and a firmware process (``wmr-hil bench``) meeting on one bus.

- :mod:`~tools.bench.run` — ``wmr-hil bench``: a scenario end to end, one merged MCAP, a summary.
- :mod:`~tools.bench.launch` — the one launcher of the pair; :mod:`~tools.bench.forked` forks
  them from a process that imported them already (campaigns).
- :mod:`~tools.bench.processes` — the two process entry points (``python -m tools.bench.processes
  plant|firmware``); :mod:`~tools.bench.plant` and :mod:`~tools.bench.firmware` their commands.
- :mod:`~tools.bench.protocol` — the stdout lines between the launcher and its processes.
- :mod:`~tools.bench.lifetime` — how a process ends: stop signals, its parent's death.
- :mod:`~tools.bench.preflight`, :mod:`~tools.bench.doctor` — checks before a run, and of the host.
- :mod:`~tools.bench.vcan`, ``vm_setup.sh``, ``vm_run.sh`` — real SocketCAN, here or in a VM;
  :mod:`~tools.bench.udp_echo` a CAN peer for transport tests.

May import: ``tools.scenario``, ``tools.command``, ``tools.tracking``, ``tools.judge``, the run reader of
``tools.analysis`` (:mod:`tools.analysis.run`), and ``tools.live.server`` (the live taps) with its
options (:mod:`tools.live.options`).
"""
