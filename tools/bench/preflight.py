"""Validation before launch: every setting of a bench run checked before any process starts.

``check_bench`` raises ValueError with one line naming the setting and why (``wmr-hil`` turns it
into ``wmr-hil bench: …`` and exit status 2); it returns the scenario with the command line's
mode, rate and duration applied, as the firmware will see it.
"""

from __future__ import annotations

from dataclasses import fields, replace

from bus.bus_time import bus_load, cyclic_schedule
from firmware_sim.config import FirmwareConfig
from tools.scenario import Scenario, build

MAX_CYCLIC_LOAD = 1.0  # the cyclic frames alone cannot take more than the whole bus


def check_bench(sc: Scenario, mode: str | None, rate: float | None, duration: float | None,
                bitrate: float) -> Scenario:
    table = {f.name: getattr(sc.firmware, f.name) for f in fields(FirmwareConfig)}
    if mode:
        table["mode"] = mode
    if rate:
        table["rate_hz"] = float(rate)
    if duration is not None:
        table["duration_s"] = float(duration)
    fw = build(FirmwareConfig, table, "firmware")  # ranges and choices, named by field
    fw.check()
    sc = replace(sc, firmware=fw, plant=replace(sc.plant, mode=fw.mode))
    if not bitrate > 0:
        raise ValueError(f"--bitrate {bitrate:g}: must be > 0 bit/s")
    wire = sc.injection.wire_bitrate
    for rate_bits, what in ((bitrate, "--bitrate"), (wire, "injection.wire_bitrate")):
        if not rate_bits:
            continue
        load = bus_load(cyclic_schedule(fw.rate_hz), rate_bits)
        if load > MAX_CYCLIC_LOAD:
            raise ValueError(f"firmware.rate_hz = {fw.rate_hz:g}: the cyclic frames (SYNC, 2 RPDO1, 2 TPDO1) "
                             f"need {100 * load:.0f} % of {what} = {rate_bits:g} bit/s; lower the rate or raise "
                             "the bit rate")
    period_ms = 1e3 / fw.rate_hz
    if fw.tpdo_loss_ms < period_ms:
        raise ValueError(f"firmware.tpdo_loss_ms = {fw.tpdo_loss_ms:g} is shorter than one period ({period_ms:g} ms "
                         f"at {fw.rate_hz:g} Hz): nothing could be predicted through")
    if fw.mode == "realtime" and fw.sync_watchdog_ms < 2 * period_ms:
        raise ValueError(f"firmware.sync_watchdog_ms = {fw.sync_watchdog_ms:g} is shorter than two periods "
                         f"({2 * period_ms:g} ms): the drives would fault on the first late SYNC")
    return sc
