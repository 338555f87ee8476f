"""Every check of the drives' bring-up (``firmware_sim.bring_up``), per drive and per step (issue 26).

The real ``bring_up`` runs against two fake drives: their SDO servers are dictionaries the test
fills, their NMT reset answers with a boot-up message of the drives the test lets boot, and any
one SDO access, or the PDO mapping, can be made to fail. Each case spoils one step of one drive
and expects the error to name that drive and that step; the good case expects the scaling and
the values written that the test works out by hand from the configuration.
"""

import contextlib
import itertools
from dataclasses import replace

import canopen
import pytest

from bus import cob_id
from bus.cia301 import NMT_RESET_NODE, NMT_START
from firmware_sim import bring_up as bring_up_module
from firmware_sim.bring_up import BringUpError, bring_up
from firmware_sim.config import FirmwareConfig

NODES = (1, 2)


class _Var:
    def __init__(self, drive, index, sub):
        self.drive, self.key = drive, (index, sub)

    def _check(self):
        fail = self.drive.fail.get(self.key)
        if fail == "abort":
            raise canopen.SdoAbortedError(0x06090011)
        if fail == "timeout":
            raise canopen.SdoCommunicationError("No SDO response received")

    @property
    def raw(self):
        self._check()
        index, _ = self.key
        if index == 0x6061 and self.key not in self.drive.store:
            return self.drive.store.get((0x6060, None), 0)   # a drive shows the mode it was given
        return self.drive.store[self.key]

    @raw.setter
    def raw(self, value):
        self._check()
        self.drive.store[self.key] = value
        self.drive.written[self.key] = value


class _Object(_Var):
    def __init__(self, drive, index):
        super().__init__(drive, index, None)
        self.index = index

    def __getitem__(self, sub):
        return _Var(self.drive, self.index, sub)


class _Sdo:
    RESPONSE_TIMEOUT = 0.3

    def __init__(self, drive):
        self.drive = drive

    def __getitem__(self, index):
        return _Object(self.drive, index)


class _Pdo:
    def __init__(self, drive):
        self.drive = drive

    def read(self, from_od=False):
        assert from_od

    def save(self):
        if self.drive.fail.get("pdo"):
            raise canopen.SdoAbortedError(0x06040041)   # object cannot be mapped to the PDO
        self.drive.pdos_saved += 1


class FakeDrive:
    def __init__(self, node):
        self.id = node
        self.store = {(0x1000, None): 0x00020192, (0x608F, 1): 4096, (0x608F, 2): 1, (0x6091, 1): 2,
                      (0x6091, 2): 1, (0x6076, None): 800}
        self.written: dict = {}
        self.fail: dict = {}
        self.pdos_saved = 0
        self.sdo = _Sdo(self)
        self.object_dictionary = {0x1000, 0x608F, 0x6091, 0x6076, 0x6072, 0x6060, 0x6061, 0x1006, 0x1017,
                                  0x1016, 0x2002, 0x2003}
        self.rpdo = {1: _Pdo(self)}
        self.tpdo = {1: _Pdo(self)}


class FakeNetwork:
    def __init__(self, booting):
        self.booting = booting
        self.commands = []
        self.watch = None
        self.nmt = self

    def send_command(self, command):
        self.commands.append(command)
        if command == NMT_RESET_NODE:
            for n in self.booting:
                self.watch(type("Msg", (), {"arbitration_id": cob_id.heartbeat(n), "data": b"\x00"}))


@pytest.fixture
def run(monkeypatch):
    @contextlib.contextmanager
    def phase(network, bus, watch):
        network.watch = watch
        yield type("Tap", (), {"errors": 0})()

    monkeypatch.setattr(bring_up_module, "sdo_phase", phase)

    def go(spoil=lambda drives: None, booting=NODES, **cfg):
        drives = {n: FakeDrive(n) for n in NODES}
        spoil(drives)
        network = FakeNetwork(booting)
        config = replace(FirmwareConfig(), bringup_timeout_s=0.1, **cfg)
        scaling = bring_up(network, None, drives, config, lambda level, text: None)
        return scaling, drives, network
    return go


def test_a_good_bring_up_configures_both_drives_and_starts_them(run):
    scaling, drives, network = run(mode="realtime", rate_hz=1000.0)
    assert network.commands == [NMT_RESET_NODE, NMT_START]
    for n in NODES:
        s, w = scaling[n], drives[n].written
        # 10 N·m at the wheel through a 2:1 gear is 5 N·m at the motor: 5000 ‰ of 1 N·m rated
        assert (s.rated_nm, s.gear, s.counts_per_wheel_rev, s.max_permille) == (1.0, 2.0, 8192, 5000)
        assert w == {(0x6076, None): 1000, (0x6072, None): 5000, (0x6060, None): 10, (0x1006, None): 1000,
                     (0x1017, None): 100, (0x1016, 1): (0x7F << 16) | 550, (0x2003, None): 20_000,
                     (0x2002, None): 20}
        assert drives[n].pdos_saved == 2


def test_lockstep_writes_its_own_sync_window(run):
    _, drives, _ = run(mode="lockstep")
    assert all(d.written[(0x2003, None)] == 1_000_000 for d in drives.values())


def test_the_torque_limit_written_saturates_at_the_objects_range(run):
    def tiny_rating(drives):
        for d in drives.values():
            d.store[(0x6076, None)] = 1   # 1 mN·m rated: 10 N·m would be 5 000 000 ‰
    scaling, drives, _ = run(tiny_rating, rated_torque_mnm=0)
    assert all(s.max_permille == 32767 for s in scaling.values())
    assert all(d.written[(0x6072, None)] == 32767 and (0x6076, None) not in d.written for d in drives.values())


@pytest.mark.parametrize("silent", NODES)
def test_a_drive_without_a_boot_up_message_fails_the_bring_up(run, silent):
    with pytest.raises(BringUpError, match=rf"no boot-up message from drive\(s\) \[{silent}\]"):
        run(booting=tuple(n for n in NODES if n != silent))


CHECKS = {
    "device type": (lambda d: d.store.__setitem__((0x1000, None), 0x00000191), "is not a CiA 402 drive"),
    "rated torque 0": (lambda d: d.store.__setitem__((0x6076, None), 0), "rated torque 0x6076 = 0 mN·m"),
    "rated torque negative": (lambda d: d.store.__setitem__((0x6076, None), -5), "rated torque 0x6076 = -5"),
    "mode not shown": (lambda d: d.store.__setitem__((0x6061, None), 8), "0x6061 does not show mode 10"),
    "pdo mapping": (lambda d: d.fail.__setitem__("pdo", True), "PDO mapping not accepted"),
}


@pytest.mark.parametrize(("node", "check"), list(itertools.product(NODES, CHECKS)))
def test_each_check_of_each_drive_fails_the_bring_up(run, node, check):
    spoil, message = CHECKS[check]
    cfg = {"rated_torque_mnm": 0} if check.startswith("rated") else {}
    with pytest.raises(BringUpError, match=rf"^drive {node}: .*{message}") as err:
        run(lambda drives: spoil(drives[node]), **cfg)
    assert f"drive {3 - node}" not in str(err.value)


ACCESSES = [((0x1000, None), "read device type"), ((0x608F, 1), "read encoder increments"),
            ((0x608F, 2), "read encoder motor revolutions"), ((0x6091, 1), "read gear motor revolutions"),
            ((0x6091, 2), "read gear shaft revolutions"), ((0x6076, None), "write rated torque"),
            ((0x6072, None), "write max torque"), ((0x6060, None), "write modes of operation"),
            ((0x6061, None), "read modes of operation display"), ((0x1006, None), "write communication cycle"),
            ((0x1017, None), "write producer heartbeat"), ((0x1016, 1), "write consumer heartbeat"),
            ((0x2003, None), "write SYNC watchdog"), ((0x2002, None), "write RPDO watchdog")]


@pytest.mark.parametrize(("node", "access", "how"), [(n, a, h) for n in NODES for a in ACCESSES
                                                      for h in ("abort", "timeout")],
                         ids=lambda x: x[1] if isinstance(x, tuple) else str(x))
def test_each_sdo_access_of_each_drive_that_fails_fails_the_bring_up(run, node, access, how):
    (index, _), what = access
    verb, name = what.split(" ", 1)

    def spoil(drives):
        drives[node].fail[access[0]] = how

    with pytest.raises(BringUpError) as err:
        run(spoil)
    text = str(err.value)
    assert text.startswith(f"drive {node}: SDO {verb} {name}") and f"(0x{index:04X})" in text
    assert ("aborted" in text) == (how == "abort")
