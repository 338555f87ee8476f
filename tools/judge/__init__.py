"""The judge: a run's verdict from the plant's side, the truth a real HIL rig has.

- :mod:`~tools.judge.plant_view` — :class:`~tools.judge.plant_view.PlantJudge`: from the plant's
  MCAP part alone (truth pose, drive states, target and applied torque, the bus as the plant saw
  it, the injections) and the scenario's reference, the tracking metrics after time zero and the
  ``plant_view`` figures (SYNC period, RPDO after SYNC, cycles without RPDO, torque sent to a drive
  not enabled, time to a safe state after each timed injection). The same for the built-in
  firmware and for a device under test: nothing of the firmware's own records is read.

May import: ``tools.scenario``, ``tools.tracking`` (the metrics) and the project's packages.
"""
