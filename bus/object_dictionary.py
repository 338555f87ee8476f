"""The emulated drive's object dictionary (``wmr_drive.eds``) and the PDO layouts it defines.

The EDS is the single source of the PDO mapping: the cyclic codecs of ``bus.codecs`` are derived
from what ``mapped_objects`` reads out of 0x1600 / 0x1A00, so a real drive's EDS with another
mapping yields codecs for that mapping.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import canopen
from canopen import objectdictionary as odt

from wmr_hil_errors import WmrHilError

EDS_PATH = Path(__file__).with_name("wmr_drive.eds")

RPDO1_COMM, RPDO1_MAP = 0x1400, 0x1600
TPDO1_COMM, TPDO1_MAP = 0x1800, 0x1A00
CONTROLWORD, STATUSWORD = 0x6040, 0x6041
MODES_OF_OPERATION, MODES_DISPLAY = 0x6060, 0x6061
POSITION_ACTUAL, VELOCITY_ACTUAL = 0x6064, 0x606C
TARGET_TORQUE, MAX_TORQUE, RATED_TORQUE, TORQUE_ACTUAL = 0x6071, 0x6072, 0x6076, 0x6077
ENCODER_RESOLUTION = 0x608F
GEAR_RATIO = 0x6091
QUICK_STOP_OPTION = 0x605A
SAMPLE_TIME_STAMP = 0x2001
RPDO_WATCHDOG_CYCLES, SYNC_WATCHDOG_US = 0x2002, 0x2003
RECEIVE_DIAGNOSTICS = 0x2010
PRODUCER_HEARTBEAT, CONSUMER_HEARTBEAT = 0x1017, 0x1016
SYNC_OVERFLOW = 0x1019
CYCLE_PERIOD = 0x1006
DEVICE_TYPE, ERROR_REGISTER = 0x1000, 0x1001
SUPPORTED_DRIVE_MODES = 0x6502
CST_MODE_BIT = 1 << 9  # 0x6502 bit 9: cyclic synchronous torque (mode 10) supported (CiA 402-2 §6.2.3)

# CiA 301 §7.5.2.35-38: PDO communication and mapping parameter records, 512 of each kind
RPDO_COMM_BASE, RPDO_MAP_BASE = 0x1400, 0x1600
TPDO_COMM_BASE, TPDO_MAP_BASE = 0x1800, 0x1A00
PDO_COUNT = 512
PDO_COB_INVALID = 1 << 31  # COB-ID bit 31: PDO does not exist / is not valid
PDO_COB_NO_RTR = 1 << 30   # bit 30: no RTR allowed on this PDO
PDO_SYNC_TYPES = range(0, 241)  # 0: acyclic synchronous, 1..240: every n-th SYNC; 254/255: event-driven

# SDO abort codes (CiA 301 table 22) the emulated drive gives
ABORT_NO_OBJECT = 0x06020000         # object does not exist in the object dictionary
ABORT_NOT_MAPPABLE = 0x06040041      # object cannot be mapped to the PDO
ABORT_PDO_LENGTH = 0x06040042        # number and length of the objects to be mapped exceed the PDO length
ABORT_VALUE_RANGE = 0x06090030       # value range of parameter exceeded


class EdsError(WmrHilError, ValueError):
    """An EDS that cannot be read or used; the message names the file and what is wrong, in one line."""

STRUCT_CHARS = {odt.BOOLEAN: "?", odt.INTEGER8: "b", odt.UNSIGNED8: "B", odt.INTEGER16: "h",
                odt.UNSIGNED16: "H", odt.INTEGER32: "i", odt.UNSIGNED32: "I"}


@dataclass(frozen=True)
class MappedObject:
    """One object mapped into a PDO: index, sub-index, size [bits], CANopen data type, name."""

    index: int
    subindex: int
    bits: int
    data_type: int
    name: str


def load_od(node_id: int, eds: str | Path = EDS_PATH) -> canopen.ObjectDictionary:
    """The object dictionary of a drive with ``node_id`` ($NODEID substituted); a file that cannot
    be read or parsed raises ``EdsError`` (one line, naming the file)."""
    path = Path(eds)
    if not path.is_file():
        raise EdsError(f"EDS {path}: no such file")
    try:
        od = canopen.import_od(str(path), node_id)
    except Exception as exc:  # configparser, canopen's own parsing, bad numbers: one line
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise EdsError(f"EDS {path} cannot be read: {reason}") from None
    if not len(od):
        raise EdsError(f"EDS {path} has no objects (is it an EDS?)")
    return od


def od_entry(od: canopen.ObjectDictionary, index: int, subindex: int | None = None) -> odt.ODVariable | None:
    """The variable ``index`` (``subindex`` of a record/array), or None if the dictionary lacks it."""
    if index not in od:
        return None
    obj = od[index]
    if isinstance(obj, (odt.ODRecord, odt.ODArray)):
        sub = 0 if subindex is None else subindex
        return obj[sub] if sub in obj else None
    return obj if subindex in (None, 0) else None


def od_default(od: canopen.ObjectDictionary, index: int, subindex: int | None = None, fallback=None):
    """The EDS's value (ParameterValue, else DefaultValue) of an entry, or ``fallback`` where the
    dictionary lacks the entry or gives it no value."""
    var = od_entry(od, index, subindex)
    if var is None:
        return fallback
    value = _od_value(var)
    return fallback if value is None else value


def pdo_records(od: canopen.ObjectDictionary, comm_base: int) -> tuple[int, ...]:
    """The PDO numbers (1-based) whose communication and mapping records both exist."""
    map_base = comm_base + 0x200
    return tuple(i + 1 for i in range(PDO_COUNT) if comm_base + i in od and map_base + i in od)


def _od_value(var: odt.ODVariable) -> int | None:
    return var.value if var.value is not None else var.default


def mapping_entry(od: canopen.ObjectDictionary, entry: int) -> tuple[odt.ODVariable | None, str]:
    """The object a mapping entry (index << 16 | sub << 8 | bits) names, and why it cannot be mapped
    ('' when it can): absent, not mappable, or another length than its data type's."""
    index, subindex, bits = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
    var = od_entry(od, index, subindex)
    if var is None:
        return None, f"0x{index:04X}:{subindex} does not exist"
    if var.data_type not in STRUCT_CHARS or bits % 8 or bits != len(var):
        return var, f"0x{index:04X}:{subindex} ({bits} bits) is not a byte-aligned integer the codecs support"
    return var, ""


def mapped_objects(od: canopen.ObjectDictionary, mapping_index: int,
                   value=None) -> tuple[MappedObject, ...]:
    """The objects mapped by a PDO mapping record (0x1600…, 0x1A00…), in transmission order.

    ``value(index, sub)``: the entry's current value (a drive's, as the master wrote it); default:
    the EDS's. Raises ValueError for mappings the byte-aligned codecs cannot serve.
    """
    if mapping_index not in od or not isinstance(od[mapping_index], (odt.ODRecord, odt.ODArray)):
        raise ValueError(f"PDO mapping 0x{mapping_index:04X} does not exist")
    record = od[mapping_index]
    get = value or (lambda index, sub: od_default(od, index, sub))
    count = get(mapping_index, 0) or 0
    out = []
    for sub in range(1, count + 1):
        entry = get(mapping_index, sub) if sub in record else None
        if entry is None:
            raise ValueError(f"PDO mapping 0x{mapping_index:04X} sub {sub}: no entry (sub 0 says {count})")
        target, problem = mapping_entry(od, entry)
        if problem:
            raise ValueError(f"PDO mapping 0x{mapping_index:04X} sub {sub}: object {problem}")
        out.append(MappedObject(entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF, target.data_type, target.name))
    if sum(m.bits for m in out) > 64:
        raise ValueError(f"PDO mapping 0x{mapping_index:04X} exceeds 8 bytes")
    return tuple(out)


def tpdo1_maps(od: canopen.ObjectDictionary, index: int) -> bool:
    """Whether the EDS's TPDO1 mapping names object ``index``."""
    count = od_default(od, TPDO1_MAP, 0, 0) or 0
    return any((od_default(od, TPDO1_MAP, s, 0) or 0) >> 16 == index for s in range(1, count + 1))


# The optional objects a run uses where the drive has them, and what the run lacks without:
# (feature, object, "what it is", "what the run does without it"). docs/real-drives.md.
OPTIONAL_FEATURES = (
    ("sample_stamp", SAMPLE_TIME_STAMP, "sample time stamp in TPDO1",
     "no stale-TPDO detection, no late-answer test by stamp, the nominal period as the sample interval"),
    ("rpdo_watchdog", RPDO_WATCHDOG_CYCLES, "RPDO watchdog in SYNC periods",
     "the drive's own RPDO watchdog is not configured: set the vendor's object by hand"),
    ("sync_watchdog", SYNC_WATCHDOG_US, "SYNC watchdog window",
     "the drive's own SYNC watchdog is not configured: set the vendor's object by hand"),
    ("master_heartbeat_consumer", CONSUMER_HEARTBEAT, "consumer heartbeat time",
     "the drive does not fault when the master's heartbeat stops"),
    ("gear_ratio", GEAR_RATIO, "gear ratio", "gear taken as 1:1 (motor = wheel)"),
    ("receive_diagnostics", RECEIVE_DIAGNOSTICS, "receive diagnostics", "no receive counters over SDO"),
)


def drive_features(od: canopen.ObjectDictionary) -> dict[str, str]:
    """Per optional feature, "on" or "off: <why> (<what the run lacks>)", from the drive's EDS."""
    out = {}
    for name, index, what, without in OPTIONAL_FEATURES:
        if index not in od:
            out[name] = f"off: the EDS has no 0x{index:04X} ({what}): {without}"
        elif index == SAMPLE_TIME_STAMP and not tpdo1_maps(od, index):
            out[name] = f"off: 0x{index:04X} is not mapped in TPDO1: {without}"
        else:
            out[name] = "on"
    return out
