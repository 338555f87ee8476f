"""The ``wmr-hil`` command line: wires controller, plant, bus and firmware together."""
