"""Run logging: each process writes its own MCAP part (chunked, zstd, JSON with JSON Schema).

Shared by ``plant_emulator`` and ``firmware_sim`` (neither may import the other, nor ``tools``);
imports nothing of the project. Merging parts and reading runs back live in ``tools``.
"""
