#!/usr/bin/env python3
"""A device under test for wmr-hil: a CiA 402 master of its own, on the ``canopen`` package alone.

It imports nothing of wmr-hil: it is what a user brings. It talks CANopen to the two emulated
drives the way it would talk to real ones — NMT reset and boot-up, SDO set-up (device type,
encoder resolution 0x608F, gear 0x6091, rated torque 0x6076, max torque 0x6072, mode 10 = cyclic
synchronous torque, cycle period 0x1006), PDO mapping written over SDO, NMT start, the CiA 402
state walk in the cyclic phase (``canopen.BaseNode402``'s tables) — and tracks the bench's
reference with a law of its own: Kanayama's kinematic law with fixed gains and a PI wheel-speed
loop giving the wheel torques, sent as target torque 0x6071 in RPDO1 before each SYNC.

Run by the bench (every option defaults to the ``WMR_HIL_*`` variable the bench sets)::

    wmr-hil bench --mode lockstep --dut 'python3 examples/dut_canopen.py'

``--lockstep`` (the default when ``WMR_HIL_MODE=lockstep``): the next SYNC goes out only once both
TPDOs of the last one arrived, so the run is deterministic and as fast as the bus allows; else a
SYNC every period on the wall clock. On SIGTERM, or at the end of ``--duration``, it stops safely:
zero torque, controlword "shutdown" (out of OPERATION ENABLED), one more SYNC, exit 0.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import signal
import sys
import threading
import time

import can
import canopen
from canopen.profiles.p402 import State402

STATUSWORD, CONTROLWORD, POSITION, TARGET_TORQUE = 0x6041, 0x6040, 0x6064, 0x6071
FAULT_RESET = 0x80


def env(name: str, default: str = "") -> str:
    return os.environ.get("WMR_HIL_" + name.upper(), default)


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--interface", default=env("interface", "socketcan"), choices=("socketcan", "udp_multicast"))
    p.add_argument("--channel", default=env("channel", "vcan0"))
    p.add_argument("--port", type=int, default=int(env("port", "0") or 0))
    p.add_argument("--rate", type=float, default=float(env("rate", "1000")), help="control rate [Hz]")
    p.add_argument("--duration", type=float, default=float(env("duration", "20")), help="trajectory time [s]")
    p.add_argument("--eds", default=env("eds"), help="the drives' EDS")
    p.add_argument("--nodes", default=env("nodes", "1,2"), help="right,left drive node ids")
    p.add_argument("--reference", default=env("reference"), help="CSV t,x,y,theta,v,omega at the control rate")
    p.add_argument("--initial", default=env("initial", "0,0,0"), help="start pose x,y,theta [m, m, rad]")
    p.add_argument("--lockstep", action=argparse.BooleanOptionalAction, default=env("mode") == "lockstep")
    p.add_argument("--gains", default="5,5,5", help="Kanayama k1,k2,k3")
    p.add_argument("--wheel-kp", type=float, default=0.8, help="wheel-speed loop P gain [N·m/(rad/s)]")
    p.add_argument("--wheel-ki", type=float, default=4.0, help="wheel-speed loop I gain [N·m/rad]")
    p.add_argument("--wheel-radius", type=float, default=0.1, help="[m]")
    p.add_argument("--half-track", type=float, default=0.3, help="[m]")
    p.add_argument("--max-torque", type=float, default=10.0, help="wheel torque limit [N·m]")
    return p.parse_args(argv)


def open_bus(a: argparse.Namespace) -> can.BusABC:
    if a.interface == "udp_multicast":   # host-local only: hop limit 0, never more
        return can.Bus(interface="udp_multicast", channel=a.channel, port=a.port, hop_limit=0, fd=False)
    return can.Bus(interface="socketcan", channel=a.channel)


def read_reference(path: str) -> list[tuple[float, ...]]:
    with open(path, newline="", encoding="utf-8") as f:
        return [tuple(float(r[k]) for k in ("t", "x", "y", "theta", "v", "omega")) for r in csv.DictReader(f)]


class Drive:
    """One CiA 402 drive: its node, its scaling read over SDO, the last TPDO."""

    def __init__(self, network: canopen.Network, node_id: int, eds: str) -> None:
        self.node = canopen.BaseNode402(node_id, eds)
        network.add_node(self.node)
        self.node.sdo.RESPONSE_TIMEOUT = 1.0
        self.statusword: int | None = None
        self.position: int | None = None
        self.updates = 0
        self.cw = 0

    def set_up(self, period_us: int, max_torque_nm: float, sync_window_us: int | None = None) -> None:
        """``sync_window_us``: the drive's SYNC watchdog window (0x2003, where it has one) to write;
        None keeps the drive's own."""
        sdo = self.node.sdo
        if sdo[0x1000].raw & 0xFFFF != 402:
            raise SystemExit(f"drive {self.node.id}: not a CiA 402 drive")
        increments, motor_revs = sdo[0x608F][1].raw, sdo[0x608F][2].raw
        gear = sdo[0x6091][1].raw / sdo[0x6091][2].raw if 0x6091 in self.node.object_dictionary else 1.0
        self.gear = gear
        self.counts_per_wheel_rev = increments / motor_revs * gear
        self.rated_nm = sdo[0x6076].raw * 1e-3
        self.max_permille = min(32767, round(max_torque_nm / gear / self.rated_nm * 1000))
        sdo[0x6072].raw = self.max_permille
        sdo[0x6060].raw = 10                                  # cyclic synchronous torque
        if sdo[0x6061].raw != 10:
            raise SystemExit(f"drive {self.node.id}: mode 10 not accepted")
        sdo[0x1006].raw = period_us
        if sync_window_us is not None and 0x2003 in self.node.object_dictionary:
            sdo[0x2003].raw = sync_window_us
        for pdo in (self.node.rpdo[1], self.node.tpdo[1]):  # the EDS's mapping, written over SDO
            pdo.read(from_od=True)
            pdo.save()
        self.node.tpdo[1].add_callback(self._on_tpdo)

    def _on_tpdo(self, pdo) -> None:
        for var in pdo:
            if var.index == STATUSWORD:
                self.statusword = var.raw
            elif var.index == POSITION:
                self.position = var.raw
        self.updates += 1

    @property
    def state(self) -> str | None:
        if self.statusword is None:
            return None
        return next((s for s, (mask, value) in State402.SW_MASK.items() if self.statusword & mask == value), None)

    def next_controlword(self) -> int:
        """The controlword that walks the drive towards OPERATION ENABLED (CiA 402's power state machine)."""
        state = self.state
        if state is None:
            return 0
        if state == "OPERATION ENABLED":
            self.cw = State402.CW_OPERATION_ENABLED
        elif state == "FAULT":   # fault reset is the rising edge of bit 7
            self.cw = 0 if self.cw & FAULT_RESET else FAULT_RESET
        else:
            self.cw = State402.CW_COMMANDS_CODE[State402.next_state_indirect(state)]
        return self.cw

    def send(self, controlword: int, torque_nm: float) -> None:
        p = round(torque_nm / self.gear / self.rated_nm * 1000)
        p = max(-self.max_permille, min(self.max_permille, p))
        pdo = self.node.rpdo[1]
        for var in pdo:
            if var.index == CONTROLWORD:
                var.raw = controlword
            elif var.index == TARGET_TORQUE:
                var.raw = p
        pdo.transmit()

    def wheel_angle(self) -> float:
        return (self.position or 0) / self.counts_per_wheel_rev * 2 * math.pi


class Tracker:
    """Kanayama's law with fixed gains (v_c, ω_c from the posture error), then a PI loop per wheel."""

    def __init__(self, a: argparse.Namespace, pose: tuple[float, float, float]) -> None:
        self.k1, self.k2, self.k3 = (float(g) for g in a.gains.split(","))
        self.kp, self.ki = a.wheel_kp, a.wheel_ki
        self.r, self.b, self.limit = a.wheel_radius, a.half_track, a.max_torque
        self.x, self.y, self.theta = pose
        self.phi: tuple[float, float] | None = None
        self.integral = [0.0, 0.0]

    def odometry(self, phi_r: float, phi_l: float, dt: float) -> tuple[float, float]:
        """Pose from the wheel angles' change; returns the wheel speeds [rad/s]."""
        if self.phi is None:
            self.phi = (phi_r, phi_l)
            return 0.0, 0.0
        dr, dl = phi_r - self.phi[0], phi_l - self.phi[1]
        self.phi = (phi_r, phi_l)
        ds, dth = self.r * (dr + dl) / 2, self.r * (dr - dl) / (2 * self.b)
        mid = self.theta + dth / 2
        self.x += ds * math.cos(mid)
        self.y += ds * math.sin(mid)
        self.theta += dth
        return dr / dt, dl / dt

    def torques(self, ref: tuple[float, ...], w_r: float, w_l: float, dt: float) -> tuple[float, float]:
        _, xr, yr, thr, vr, wr = ref
        dx, dy = xr - self.x, yr - self.y
        c, s = math.cos(self.theta), math.sin(self.theta)
        e1, e2 = c * dx + s * dy, -s * dx + c * dy
        e3 = math.atan2(math.sin(thr - self.theta), math.cos(thr - self.theta))
        v_c = vr * math.cos(e3) + self.k1 * e1
        w_c = wr + vr * (self.k2 * e2 + self.k3 * math.sin(e3))
        out = []
        for i, (want, got) in enumerate((((v_c + self.b * w_c) / self.r, w_r), ((v_c - self.b * w_c) / self.r, w_l))):
            err = want - got
            tau = self.kp * err + self.ki * self.integral[i]
            if abs(tau) < self.limit:   # no wind-up while saturated
                self.integral[i] += err * dt
            out.append(max(-self.limit, min(self.limit, tau)))
        return out[0], out[1]


def main(argv=None) -> int:
    a = parse_args(argv)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    reference = read_reference(a.reference)
    period = 1.0 / a.rate
    bus = open_bus(a)
    network = canopen.Network(bus)
    network.connect()
    nodes = [int(n) for n in a.nodes.split(",")]
    drives = [Drive(network, n, a.eds) for n in nodes]
    booted = set()
    for n in nodes:
        network.subscribe(0x700 + n, lambda cob, data, _t, n=n: booted.add(n) if data[:1] == b"\x00" else None)
    # reset node (all): each drive answers with its boot-up message; asked again each second until
    # every drive has answered (a reset can be lost: a drive whose receive queue was not yet served)
    deadline, again = time.monotonic() + 20.0, 0.0
    while booted != set(nodes) and time.monotonic() < deadline and not stop.is_set():
        if time.monotonic() >= again:
            network.nmt.send_command(0x81)
            again = time.monotonic() + 1.0
        time.sleep(0.005)
    if booted != set(nodes):
        print(f"dut: no boot-up from drive(s) {sorted(set(nodes) - booted)}", file=sys.stderr)
        return 3
    # lockstep: the next SYNC waits for the answers to the last, so a SYNC may come late by however
    # long the host holds a process; the drives' SYNC watchdog (0x2003) must not take that for a
    # lost master (the built-in firmware writes firmware.lockstep_sync_watchdog_ms = 1 s likewise)
    window = 1_000_000 if a.lockstep else None
    for d in drives:
        d.set_up(round(period * 1e6), a.max_torque, window)
    network.nmt.send_command(0x01)   # start (all)
    print(f"dut: drives {nodes} set up, {a.rate:g} Hz, {'lockstep' if a.lockstep else 'real time'}", flush=True)

    x0, y0, th0 = (float(v) for v in a.initial.split(","))
    tracker = Tracker(a, (x0, y0, th0))
    counter, k0, k, next_t = 0, None, 0, time.monotonic()
    torques = (0.0, 0.0)
    seen = [d.updates for d in drives]
    safe_stop = False   # latched at a drive's fault once tracking ran: every drive shut down, none re-enabled
    while not stop.is_set():
        if k0 is not None and not safe_stop and any(d.state in ("FAULT", "FAULT REACTION ACTIVE") for d in drives):
            safe_stop = True
            print(f"dut: drive fault ({[d.state for d in drives]}): safe stop, drives shut down", flush=True)
        enabled = all(d.state == "OPERATION ENABLED" for d in drives)
        for d, tau in zip(drives, torques):
            if safe_stop:
                d.send(State402.CW_SHUTDOWN, 0.0)
            else:
                d.send(d.next_controlword(), tau if enabled else 0.0)
        if not a.lockstep:
            next_t += period
            time.sleep(max(0.0, next_t - time.monotonic()))
        counter = counter % 240 + 1
        seen = [d.updates for d in drives]
        network.sync.transmit(counter)
        wait_until = time.monotonic() + (1.0 if a.lockstep else 0.8 * period)
        while any(d.updates == s for d, s in zip(drives, seen)) and time.monotonic() < wait_until:
            time.sleep(0.00005)
        if safe_stop or not all(d.state == "OPERATION ENABLED" for d in drives):
            torques = (0.0, 0.0)
            if safe_stop:   # trajectory time goes on (the run ends at its duration)
                k += 1
                if k * period >= a.duration:
                    break
            continue
        if k0 is None:
            k0 = k
        i = k - k0
        if i >= len(reference) or i * period >= a.duration:
            break
        w_r, w_l = tracker.odometry(drives[0].wheel_angle(), drives[1].wheel_angle(), period)
        torques = tracker.torques(reference[i], w_r, w_l, period)
        k += 1
    for d in drives:   # safe stop: zero torque, out of OPERATION ENABLED, applied at one more SYNC
        d.send(State402.CW_SHUTDOWN, 0.0)
    network.sync.transmit(counter % 240 + 1)
    time.sleep(0.05)
    print(f"dut: done after {k} cycles of tracking", flush=True)
    network.disconnect()
    return 0


if __name__ == "__main__":
    sys.exit(main())
