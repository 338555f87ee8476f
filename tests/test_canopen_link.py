"""The drive's EDS served by canopen's SDO server, read and written by canopen's SDO client."""

import threading
import time
import uuid

import can
import canopen
import pytest

from bus.canopen_link import deliver, local_drive, network_on, remote_drive, sdo_phase


@pytest.fixture()
def served_drive():
    channel = f"sdo-{uuid.uuid4()}"
    drive_bus = can.Bus(interface="virtual", channel=channel)
    master_bus = can.Bus(interface="virtual", channel=channel)
    drive_net = network_on(drive_bus)
    drive = local_drive(drive_net, 1)
    stop = threading.Event()

    def drive_loop():  # the drive process's own receive loop
        while not stop.is_set():
            msg = drive_bus.recv(0.02)
            if msg is not None:
                deliver(drive_net, msg)

    t = threading.Thread(target=drive_loop, daemon=True)
    t.start()
    master_net = network_on(master_bus)
    remote = remote_drive(master_net, 1)
    remote.sdo.RESPONSE_TIMEOUT = 1.0
    with sdo_phase(master_net, master_bus):
        yield drive, remote
    stop.set()
    t.join(1)
    drive_bus.shutdown()
    master_bus.shutdown()


def test_sdo_read_write_and_abort(served_drive):
    drive, remote = served_drive
    assert remote.sdo[0x6076].raw == 1000              # rated torque, mN·m
    assert remote.sdo[0x608F][1].raw == 4096           # encoder increments
    assert remote.sdo[0x1400][1].raw == 0x201          # RPDO1 COB-ID, $NODEID substituted
    remote.sdo[0x6060].raw = 10                        # cyclic synchronous torque
    assert drive.sdo[0x6060].raw == 10
    with pytest.raises(canopen.SdoAbortedError) as exc:
        remote.sdo.upload(0x6099, 0)
    assert exc.value.code == 0x06020000                # object does not exist in the OD
    with pytest.raises(canopen.SdoAbortedError) as exc:
        remote.sdo.download(0x6041, 0, b"\x00\x00")    # statusword is read-only
    assert exc.value.code == 0x06010002


def test_a_heartbeat_time_written_starts_no_canopen_heartbeat_thread():
    """The emulated drive sends its heartbeat from the plant's loop; canopen's NmtSlave would start
    a periodic task of its own on a 0x1017 write — the network refuses to start one."""
    channel = f"hb-{uuid.uuid4()}"
    drive_bus = can.Bus(interface="virtual", channel=channel)
    listener = can.Bus(interface="virtual", channel=channel)
    try:
        drive = local_drive(network_on(drive_bus), 1)
        drive.sdo[0x1017].raw = 20                 # 20 ms: canopen's own task would send ~25 in 0.5 s
        assert drive.sdo[0x1017].raw == 20
        deadline = time.monotonic() + 0.5
        heartbeats = 0
        while time.monotonic() < deadline:
            msg = listener.recv(0.05)
            heartbeats += msg is not None and msg.arbitration_id == 0x701
        assert heartbeats == 0
    finally:
        drive_bus.shutdown()
        listener.shutdown()
