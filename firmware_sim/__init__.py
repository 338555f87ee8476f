"""The controller firmware: a CANopen master running the tracking controller at a fixed rate.

Built as the deployment template for two real CiA 402 drives on ``can0``: nothing in here knows
that the drives are emulated. See ``docs/real-drives.md``.
"""
