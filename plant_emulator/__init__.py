"""The world: rigid-body robot, motors, encoders, disturbances and the emulated drives.

Never imports ``controller``: the plant's true parameters are configured separately from the
controller's nominal model, so that model error can be tested.
"""
