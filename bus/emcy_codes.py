"""Emergency error codes (CiA 301 table 21, CiA 402) that the emulated drives send."""

from __future__ import annotations

NO_ERROR = 0x0000
GENERIC = 0x1000
HEARTBEAT_LOST = 0x8130  # life guard / heartbeat error (master heartbeat lost)
PDO_LENGTH = 0x8210  # PDO not processed due to length error
RPDO_TIMEOUT = 0x8250
SYNC_TIMEOUT = 0x8700  # manufacturer-specific use of the SYNC error area
EXCESS_TORQUE = 0x8311  # target torque beyond 0x6072 (saturated)
DEVICE_FAULT = 0x5000  # device hardware (injected drive fault)

# Error register 0x1001 bits
ERR_REG_GENERIC = 1 << 0
ERR_REG_CURRENT = 1 << 1
ERR_REG_COMMUNICATION = 1 << 4
