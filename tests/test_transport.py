"""Transports: real OS processes over host-local UDP multicast (hop limit 0), auto order, refusal."""

import struct
import subprocess
import sys
import uuid

import can
import pytest

from bus.transport import (
    TransportConfig,
    TransportError,
    channel_for_run,
    kernel_has_can,
    open_bus,
    open_udp_multicast,
    socketcan_problem,
)
from tools.bench.udp_echo import REPLY, REQUEST, STREAM


def _peer(mode, group, port, count):
    p = subprocess.Popen([sys.executable, "-m", "tools.bench.udp_echo", mode, group, str(port), str(count)],
                         stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "ready"
    return p


@pytest.fixture()
def channel():
    return channel_for_run(f"test-{uuid.uuid4()}")


def test_ping_pong_10000_frames_between_processes(channel):
    group, port = channel
    peer = _peer("echo", group, port, 5000)
    bus = open_udp_multicast(group, port)
    try:
        for seq in range(5000):  # 5000 requests + 5000 replies = 10 000 frames exchanged
            bus.send(can.Message(arbitration_id=REQUEST, data=struct.pack("<I", seq), is_extended_id=False))
            while True:
                msg = bus.recv(2.0)
                assert msg is not None, f"reply {seq} lost"
                if msg.arbitration_id == REPLY:  # our own request comes back too (python-can #1349)
                    break
            assert struct.unpack("<I", msg.data)[0] == seq
    finally:
        bus.shutdown()
    assert peer.wait(10) == 0
    assert peer.stdout.read().strip() == "done 5000"


def test_stream_10000_frames_lossless_and_in_order(channel):
    group, port = channel
    bus = open_udp_multicast(group, port)
    peer = _peer("stream", group, port, 10000)
    got = []
    try:
        while len(got) < 10000:
            msg = bus.recv(5.0)
            assert msg is not None, f"stream stopped after {len(got)} frames"
            if msg.arbitration_id == STREAM:
                got.append(struct.unpack("<I", msg.data)[0])
    finally:
        bus.shutdown()
    assert peer.wait(10) == 0
    assert got == list(range(10000))


def test_two_benches_do_not_hear_each_other():
    (g1, p1), (g2, p2) = channel_for_run("bench-a"), channel_for_run("bench-b")
    assert (g1, p1) != (g2, p2)
    a, b = open_udp_multicast(g1, p1), open_udp_multicast(g2, p2)
    try:
        a.send(can.Message(arbitration_id=0x80, data=b"\x01", is_extended_id=False))
        assert b.recv(0.3) is None
    finally:
        a.shutdown()
        b.shutdown()


def test_nonzero_hop_limit_is_refused():
    with pytest.raises(TransportError, match="hop limit 1 refused"):
        open_udp_multicast("239.192.0.1", 30000, hop_limit=1)
    with pytest.raises(TransportError, match="hop limit 2 refused"):
        open_bus(TransportConfig(kind="udp_multicast", hop_limit=2))


def test_run_channels_are_organisation_local_multicast():
    for i in range(200):
        group, port = channel_for_run(str(i))
        octets = [int(x) for x in group.split(".")]
        assert octets[0] == 239 and 192 <= octets[1] <= 195 and 20000 <= port < 60000


@pytest.mark.skipif(kernel_has_can(), reason="this host has CAN: auto picks socketcan (vcan tests cover it)")
def test_auto_without_can_picks_udp_multicast_and_says_why(channel):
    bus, desc = open_bus(TransportConfig(kind="auto", channel=channel[0], port=channel[1]))
    try:
        assert desc.startswith(f"udp_multicast on {channel[0]}:{channel[1]} (hop limit 0; auto: socketcan:")
    finally:
        bus.shutdown()


def test_auto_falls_back_to_virtual_only_in_process():
    cfg = TransportConfig(kind="auto", channel="not-an-address", socketcan_channel="nosuchcan0")
    with pytest.raises(TransportError,
                       match=r"no transport available: socketcan: .*udp_multicast on not-an-address"):
        open_bus(cfg)
    bus, desc = open_bus(cfg, in_process=True)
    try:
        assert desc.startswith("virtual (auto: socketcan:")
    finally:
        bus.shutdown()


def test_missing_vcan_says_how_to_create_it():
    problem = socketcan_problem("vcan7")
    assert problem is not None
    assert "wmr-hil vcan up vcan7" in problem
    with pytest.raises(TransportError, match="wmr-hil vcan up vcan7"):
        open_bus(TransportConfig(kind="socketcan", channel="vcan7"))


@pytest.mark.skipif(kernel_has_can(), reason="this host has CAN: 'vcan up' would succeed (vcan tests cover it)")
def test_vcan_up_without_the_module_says_what_is_missing_in_one_line():
    import os
    import shutil

    r = subprocess.run([sys.executable, "-m", "tools.cli", "vcan", "up", "vcan9"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 1 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("wmr-hil vcan: ")
    if os.geteuid() != 0:
        assert lines[0] == "wmr-hil vcan: creating a vcan interface needs root: run 'sudo wmr-hil vcan up'"
    elif shutil.which("ip") is None:
        assert lines[0] == "wmr-hil vcan: the 'ip' command is missing: apt-get install iproute2"
    else:  # root on a kernel without CAN: the module is what is missing, and the way round it is named
        assert "no vcan module" in lines[0] and "--transport udp_multicast" in lines[0]


def test_unknown_transport():
    with pytest.raises(TransportError, match="transport must be one of"):
        open_bus(TransportConfig(kind="serial"))


def test_virtual_in_process_round_trip():
    cfg = TransportConfig(kind="virtual", channel=f"v-{uuid.uuid4()}")
    (a, _), (b, _) = open_bus(cfg), open_bus(cfg)
    try:
        a.send(can.Message(arbitration_id=0x181, data=b"\x01\x02", is_extended_id=False))
        msg = b.recv(10.0)   # the event, not its speed: a shared host may take its time
        assert msg.arbitration_id == 0x181 and bytes(msg.data) == b"\x01\x02"
    finally:
        a.shutdown()
        b.shutdown()
