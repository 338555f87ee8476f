"""``wmr-hil eds check FILE``: whether this firmware can drive the drive an EDS describes.

One line per finding — ``ok``, ``warn`` (drivable, but look), ``lacks`` (an optional feature the
run does without: docs/real-drives.md) or ``FAIL`` (the bring-up or the cyclic phase would refuse
it) — then ``drivable: yes|no``. The checks are those the bring-up (``firmware_sim/bring_up.py``)
and the codecs (``bus/codecs.py``) make, read from the file instead of the drive.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

from bus import cob_id
from bus.cia402 import MODE_CYCLIC_SYNC_TORQUE
from bus.object_dictionary import (
    CONTROLWORD,
    CST_MODE_BIT,
    CYCLE_PERIOD,
    DEVICE_TYPE,
    ENCODER_RESOLUTION,
    GEAR_RATIO,
    MAX_TORQUE,
    MODES_DISPLAY,
    MODES_OF_OPERATION,
    PDO_COB_INVALID,
    POSITION_ACTUAL,
    PRODUCER_HEARTBEAT,
    RATED_TORQUE,
    RPDO1_COMM,
    RPDO1_MAP,
    STATUSWORD,
    SUPPORTED_DRIVE_MODES,
    TARGET_TORQUE,
    TPDO1_COMM,
    TPDO1_MAP,
    EdsError,
    drive_features,
    load_od,
    mapped_objects,
    od_default,
)

NODE = 1  # $NODEID is substituted with this to check the COB-IDs


@dataclass(frozen=True)
class Finding:
    level: str  # ok | warn | lacks | FAIL
    text: str

    def line(self) -> str:
        return f"{self.level:<5} {self.text}"


def check_eds(path: str) -> list[Finding]:
    """Every finding for the EDS at ``path`` (an unreadable file: one FAIL)."""
    try:
        od = load_od(NODE, path)
    except EdsError as exc:
        return [Finding("FAIL", str(exc))]
    out: list[Finding] = []
    ok = lambda text: out.append(Finding("ok", text))  # noqa: E731
    warn = lambda text: out.append(Finding("warn", text))  # noqa: E731
    fail = lambda text: out.append(Finding("FAIL", text))  # noqa: E731

    device = od_default(od, DEVICE_TYPE)
    if device is None:
        fail("no device type 0x1000: the bring-up reads it first")
    elif device & 0xFFFF != 402:
        fail(f"device type 0x1000 = 0x{device:08X}: profile {device & 0xFFFF}, not a CiA 402 drive")
    else:
        ok(f"device type 0x1000 = 0x{device:08X}: CiA 402 drive")

    modes = od_default(od, SUPPORTED_DRIVE_MODES)
    if modes is None:
        warn("no supported drive modes 0x6502: CST (mode 10) support is found out only at bring-up (0x6061)")
    elif not modes & CST_MODE_BIT:
        fail(f"0x6502 = 0x{modes:08X}: cyclic synchronous torque (mode {MODE_CYCLIC_SYNC_TORQUE}, bit 9) "
             "not supported")
    else:
        ok(f"0x6502 = 0x{modes:08X}: cyclic synchronous torque (mode {MODE_CYCLIC_SYNC_TORQUE}) supported")

    needed = ((MODES_OF_OPERATION, None, "modes of operation (written 10)"),
              (MODES_DISPLAY, None, "modes of operation display (checked 10)"),
              (ENCODER_RESOLUTION, 1, "encoder increments 0x608F:1 (read)"),
              (ENCODER_RESOLUTION, 2, "encoder motor revolutions 0x608F:2 (read)"),
              (RATED_TORQUE, None, "motor rated torque 0x6076 (read; written unless rated_torque_mnm = 0)"),
              (MAX_TORQUE, None, "max torque 0x6072 (written)"),
              (CYCLE_PERIOD, None, "communication cycle period 0x1006 (written)"),
              (PRODUCER_HEARTBEAT, None, "producer heartbeat time 0x1017 (written)"))
    missing = []
    for index, sub, what in needed:
        if index not in od or (sub is not None and sub not in od[index]):
            missing.append(index)
            fail(f"no {what}" + (f" (0x{index:04X})" if f"0x{index:04X}" not in what else ""))
        elif index in (ENCODER_RESOLUTION, RATED_TORQUE) and not od_default(od, index, sub):
            fail(f"{what}: the EDS gives no default value (or 0): the scaling cannot be read")
    if not missing:
        inc, revs = od_default(od, ENCODER_RESOLUTION, 1), od_default(od, ENCODER_RESOLUTION, 2)
        rated = od_default(od, RATED_TORQUE)
        if inc and revs and rated:
            ok(f"scaling: {inc}/{revs} increments per motor revolution, rated torque {rated} mN·m")
    if GEAR_RATIO in od:
        ok(f"gear ratio 0x6091 = {od_default(od, GEAR_RATIO, 1)}:{od_default(od, GEAR_RATIO, 2)}")

    for name, comm, mapping, must, default_cob in (
            ("RPDO1", RPDO1_COMM, RPDO1_MAP, (CONTROLWORD, TARGET_TORQUE), cob_id.rpdo1(NODE)),
            ("TPDO1", TPDO1_COMM, TPDO1_MAP, (STATUSWORD, POSITION_ACTUAL), cob_id.tpdo1(NODE))):
        try:
            objects = mapped_objects(od, mapping)
        except ValueError as exc:
            fail(f"{name}: {exc}")
            continue
        mapped = {m.index for m in objects}
        layout = " + ".join(f"0x{m.index:04X}" for m in objects) or "nothing"
        lacking = [f"0x{i:04X}" for i in must if i not in mapped]
        if lacking:
            fail(f"{name} maps {layout}: it must map {' and '.join(f'0x{i:04X}' for i in must)} "
                 f"({', '.join(lacking)} missing)")
        else:
            ok(f"{name} maps {layout} ({sum(m.bits for m in objects) // 8} bytes)")
        cob = od_default(od, comm, 1)
        if cob is None:
            fail(f"{name}: no COB-ID in 0x{comm:04X}:1")
        elif cob & PDO_COB_INVALID:
            warn(f"{name}: COB-ID 0x{cob:08X} marked invalid in the EDS; the bring-up writes it valid")
        elif cob & 0x7FF != default_cob:
            fail(f"{name}: COB-ID 0x{cob & 0x7FF:03X} for node {NODE}, not the predefined 0x{default_cob:03X} "
                 "the firmware listens on")
        kind = od_default(od, comm, 2)
        if name == "TPDO1" and kind is not None and kind != 1:
            (fail if 1 < kind <= 240 else warn)(
                f"TPDO1 transmission type {kind}: the firmware wants a sample at every SYNC (type 1)")

    for feature, state in drive_features(od).items():
        if state != "on":
            out.append(Finding("lacks", f"{feature}: {state.removeprefix('off: ')}"))
    return out


def drivable(findings: list[Finding]) -> bool:
    return not any(f.level == "FAIL" for f in findings)


def cmd_eds_check(args: argparse.Namespace) -> int:
    findings = check_eds(args.file)
    for f in findings:
        print(f.line())
    ok = drivable(findings)
    print(f"drivable: {'yes' if ok else 'no'} ({args.file})")
    return 0 if ok else 1


def add_eds_parser(sub) -> None:
    """``eds check FILE``."""
    e = sub.add_parser("eds", help="check a drive's EDS against this firmware")
    esub = e.add_subparsers(dest="eds_command", required=True)
    c = esub.add_parser("check", help="whether this firmware can drive the drive an EDS describes (exit 0: "
                                      "drivable, 1: not), one line per finding")
    c.add_argument("file", help="the drive's EDS")
    c.set_defaults(func=cmd_eds_check)
