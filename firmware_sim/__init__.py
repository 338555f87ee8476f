"""The controller firmware: a CANopen master running the tracking controller at a fixed rate.

Built as the deployment template for two real CiA 402 drives on ``can0``: nothing in here knows
that the drives are emulated. See ``docs/real-drives.md``.

Modules by role: ``firmware`` the cyclic executive (read → update → write) and bring-up wiring;
``intake`` which TPDO is this cycle's sample (fresh, stale, late); ``supervisor`` one
``DriveHealth`` per drive, the loss window and the gap log, faults to ``safety``; ``params`` the
MAVLink parameter table; ``records`` the log messages; ``drives`` SDO bring-up; ``realtime`` the
OS requests; ``mavlink_link`` the ground-station link. The control step itself is
``controller.digital_step``.
"""
