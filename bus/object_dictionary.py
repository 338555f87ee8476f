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
    """The object dictionary of a drive with ``node_id`` ($NODEID substituted)."""
    return canopen.import_od(str(eds), node_id)


def _od_value(var: odt.ODVariable) -> int:
    return var.value if var.value is not None else var.default


def mapped_objects(od: canopen.ObjectDictionary, mapping_index: int) -> tuple[MappedObject, ...]:
    """The objects mapped by a PDO mapping record (0x1600…, 0x1A00…), in transmission order.

    Raises ValueError for mappings the byte-aligned codecs cannot serve.
    """
    record = od[mapping_index]
    count = _od_value(record[0])
    out = []
    for sub in range(1, count + 1):
        entry = _od_value(record[sub])
        index, subindex, bits = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
        target = od[index] if subindex == 0 and not isinstance(od[index], (odt.ODRecord, odt.ODArray)) \
            else od[index][subindex]
        if target.data_type not in STRUCT_CHARS or bits % 8 or bits != len(target):
            raise ValueError(f"PDO mapping 0x{mapping_index:04X} sub {sub}: object 0x{index:04X}:{subindex} "
                             f"({bits} bits) is not a byte-aligned integer the codecs support")
        out.append(MappedObject(index, subindex, bits, target.data_type, target.name))
    if sum(m.bits for m in out) > 64:
        raise ValueError(f"PDO mapping 0x{mapping_index:04X} exceeds 8 bytes")
    return tuple(out)
