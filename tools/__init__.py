"""The ``wmr-hil`` command: wires controller, plant, bus and firmware together, one wing a capability.

- :mod:`tools.cli` — the door: the ``wmr-hil`` parser; each wing adds its own sub-commands.
- :mod:`tools.scenario` — scenario files (TOML), shared by every wing.
- :mod:`tools.command` — how a command's errors become one line and an exit status.
- ``tools/bench/`` — a plant and a firmware (or the user's device under test) on one bus: the
  launcher, the two process entry points, their lifetime, doctor, preflight, vcan.
- ``tools/judge/`` — a run's verdict from the plant's side, for the built-in firmware or a device
  under test.
- ``tools/campaign/`` — many bench cases: the campaign file, executors, verdicts, reports.
- ``tools/analysis/`` — timing, jitter and bus-load of a run or of any CAN log; ``formats/`` holds
  one reader a log format.
- ``tools/live/`` — the live view (a Foxglove server), its layout and replay.
- ``tools/tracking/`` — how well the robot followed the reference: the in-process closed loop,
  the metrics, the paper's figures.

A wing may import ``tools.scenario``, ``tools.command``, the public modules of the wings below
it (``tests/test_layout.py`` holds the table) and the project's other packages.
"""
