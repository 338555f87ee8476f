"""CiA 301 (CANopen application layer) vocabulary: NMT commands and states, heartbeat, EMCY.

Written as the standard reads (CiA 301 §7.2.8.3 NMT services, §7.2.8.3.2 heartbeat, §7.2.7 EMCY
with table 21 "Emergency error codes"); the COB-IDs are in ``bus.cob_id``, the byte layouts in
``bus.codecs``. Both processes take these numbers from here: the master's bring-up and firmware
(``firmware_sim``), the emulated drives and the plant loop (``plant_emulator``).
"""

from __future__ import annotations

# NMT command specifiers (byte 0 of an NMT frame, COB-ID 0x000; byte 1 is the node id, 0 = all)
NMT_START = 0x01  # start remote node → OPERATIONAL
NMT_STOP = 0x02  # stop remote node → STOPPED
NMT_PRE_OPERATIONAL = 0x80  # enter PRE-OPERATIONAL
NMT_RESET_NODE = 0x81  # reset node (application and communication) → boot-up
NMT_RESET_COMMUNICATION = 0x82  # reset communication → boot-up

# NMT states as a heartbeat producer sends them (the one data byte of COB-ID 0x700 + node)
HB_BOOTUP = 0x00  # the boot-up message, sent once after a reset
HB_STOPPED = 0x04
HB_OPERATIONAL = 0x05
HB_PRE_OPERATIONAL = 0x7F

# EMCY error codes (table 21; CiA 402 where noted) that the emulated drives send
EMCY_NO_ERROR = 0x0000  # error reset / no error
EMCY_GENERIC = 0x1000
EMCY_DEVICE_FAULT = 0x5000  # device hardware (injected drive fault)
EMCY_HEARTBEAT_LOST = 0x8130  # life guard / heartbeat error (master heartbeat lost)
EMCY_PDO_LENGTH = 0x8210  # PDO not processed due to length error
EMCY_RPDO_TIMEOUT = 0x8250
EMCY_EXCESS_TORQUE = 0x8311  # target torque beyond 0x6072 (saturated)
EMCY_SYNC_TIMEOUT = 0x8700  # manufacturer-specific use of the SYNC error area
EMCY_COMMUNICATION_CLASS = 0x8000  # high nibble 8: communication errors (sets error register bit 4)

# Error register 0x1001 bits (sent in byte 2 of every EMCY)
ERR_REG_GENERIC = 1 << 0
ERR_REG_CURRENT = 1 << 1
ERR_REG_COMMUNICATION = 1 << 4


def heartbeat_expired(now_ns: int, last_ns: int, limit_ns: int, bench_now_ns: int | None = None,
                      bench_last_ns: int | None = None) -> bool:
    """A consumer's heartbeat check (§7.2.8.3.2.2): the producer's last heartbeat at monotonic
    ``last_ns`` is older than ``limit_ns`` at ``now_ns``. In a lockstep bench (``bench_now_ns`` and
    ``bench_last_ns``: the bench's own time then and at that heartbeat) it must be older in bench
    time as well: a host that stalls the bench ages the clock alone (bench time waits), a bench
    faster than real time ages bench time alone, a producer that stopped ages both."""
    if now_ns - last_ns <= limit_ns:
        return False
    return bench_now_ns is None or bench_last_ns is None or bench_now_ns - bench_last_ns > limit_ns
