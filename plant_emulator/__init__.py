"""The world: rigid-body robot, motors, encoders, disturbances, the emulated drives and every
injected fault (``injection.py``), served on the bus by one process (``process.py``).

Never imports ``controller``: the plant's true parameters are configured separately from the
controller's nominal model, so that model error can be tested.
"""
