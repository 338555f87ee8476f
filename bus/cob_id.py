"""CANopen pre-defined connection set (CiA 301): COB-IDs of the objects the bench uses."""

from __future__ import annotations

NMT = 0x000
SYNC = 0x080
EMCY_BASE = 0x080
TPDO1_BASE = 0x180
RPDO1_BASE = 0x200
SDO_TX_BASE = 0x580  # server → client (drive answers)
SDO_RX_BASE = 0x600  # client → server (master requests)
HEARTBEAT_BASE = 0x700
MASTER_NODE_ID = 0x7F  # node id of the firmware's heartbeat (consumed by drives via 0x1016)


def check_node_id(node: int) -> int:
    """A CANopen node id is 1…127."""
    if not 1 <= node <= 127:
        raise ValueError(f"CANopen node id must be 1..127, not {node}")
    return node


def emcy(node: int) -> int:
    return EMCY_BASE + node


def tpdo1(node: int) -> int:
    return TPDO1_BASE + node


def rpdo1(node: int) -> int:
    return RPDO1_BASE + node


def sdo_tx(node: int) -> int:
    return SDO_TX_BASE + node


def sdo_rx(node: int) -> int:
    return SDO_RX_BASE + node


def heartbeat(node: int) -> int:
    return HEARTBEAT_BASE + node
