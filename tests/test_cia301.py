"""The CiA 301 vocabulary is one table: the standard's numbers, used by codecs, firmware and plant."""

import ast
import pathlib

from bus import cia301, cia402
from bus.codecs import NmtCommand, codecs_from_od, encode_heartbeat, encode_nmt
from bus.object_dictionary import load_od

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_nmt_commands_and_states_are_the_standards_numbers():
    # CiA 301 §7.2.8.3.1 (NMT command specifiers) and §7.2.8.3.2 (heartbeat states), from the standard
    assert (cia301.NMT_START, cia301.NMT_STOP, cia301.NMT_PRE_OPERATIONAL) == (0x01, 0x02, 0x80)
    assert (cia301.NMT_RESET_NODE, cia301.NMT_RESET_COMMUNICATION) == (0x81, 0x82)
    assert (cia301.HB_BOOTUP, cia301.HB_STOPPED, cia301.HB_OPERATIONAL, cia301.HB_PRE_OPERATIONAL) == (
        0x00, 0x04, 0x05, 0x7F)
    assert cia402.MODE_CYCLIC_SYNC_TORQUE == 10  # CiA 402-2, 0x6060 value 10


def test_codecs_encode_the_table_values():
    assert encode_nmt(cia301.NMT_START, 3) == b"\x01\x03"
    assert encode_heartbeat(cia301.HB_PRE_OPERATIONAL) == b"\x7f"
    codec = codecs_from_od(load_od(1), (1,))
    assert codec.decode(0x000, b"\x81\x00") == NmtCommand(0x81, 0)


def _numbers_assigned_to_nmt_names(path: pathlib.Path) -> list[str]:
    tree = ast.parse(path.read_text())
    return [t.id for node in ast.walk(tree) if isinstance(node, ast.Assign)
            for t in node.targets if isinstance(t, ast.Name) and t.id.startswith(("NMT_", "HB_"))]


def test_no_other_module_defines_nmt_commands_or_states():
    others = [p for d in ("bus", "firmware_sim", "plant_emulator", "tools")
              for p in (ROOT / d).glob("*.py") if p.name != "cia301.py"]
    assert {str(p.relative_to(ROOT)): names for p in others if (names := _numbers_assigned_to_nmt_names(p))} == {}


def test_plant_loop_compares_nmt_states_by_name():
    # the plant loop once wrote the states as bare numbers (0x04, 0x05) next to ``nmt_state``
    source = (ROOT / "plant_emulator" / "process.py").read_text()
    assert "nmt_state == 0x" not in source and "nmt_state != 0x" not in source
