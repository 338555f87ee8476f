"""DBC export: frames produced by the codecs decode to the same values with cantools."""

import subprocess
import sys

import cantools
from hypothesis import given
from hypothesis import strategies as st

from bus.codecs import codecs_from_od, encode_sync
from bus.dbc import dbc_text
from bus.object_dictionary import load_od

CODEC = codecs_from_od(load_od(1), (1, 2))
DB = cantools.database.load_string(dbc_text(CODEC), "dbc")


@given(st.sampled_from([1, 2]), st.integers(0, 0xFFFF), st.integers(-32768, 32767))
def test_rpdo_decodes_in_dbc(node, cw, torque):
    assert DB.decode_message(0x200 + node, CODEC.encode_rpdo(cw, torque)) == {
        f"Controlword_{node}": cw, f"TargetTorque_{node}": torque}


@given(st.sampled_from([1, 2]), st.integers(0, 0xFFFF), st.integers(-2 ** 31, 2 ** 31 - 1),
       st.integers(0, 0xFFFF))
def test_tpdo_decodes_in_dbc(node, sw, pos, stamp):
    assert DB.decode_message(0x180 + node, CODEC.encode_tpdo(sw, pos, stamp)) == {
        f"Statusword_{node}": sw, f"PositionActual_{node}": pos, f"SampleTimeUs_{node}": stamp}


def test_sync_and_units():
    assert DB.decode_message(0x80, encode_sync(9)) == {"SyncCounter": 9}
    assert DB.get_message_by_name("RPDO1_1").get_signal_by_name("TargetTorque_1").unit == "permille"
    assert {m.frame_id for m in DB.messages} == {0x80, 0x0, 0x77F, 0x201, 0x202, 0x181, 0x182, 0x701, 0x702,
                                                  0x81, 0x82}


def test_cli_writes_dbc(tmp_path):
    out = tmp_path / "bench.dbc"
    r = subprocess.run([sys.executable, "-m", "tools.cli", "dbc", "--nodes", "1", "2", "3", "-o", str(out)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    db = cantools.database.load_file(str(out))
    assert db.get_message_by_frame_id(0x183).name == "TPDO1_3"
