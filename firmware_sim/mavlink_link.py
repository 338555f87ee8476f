"""MAVLink 2 link of the firmware for ground stations (MAVProxy, QGroundControl) and pymavlink scripts.

Vehicle-simulator convention: telemetry goes to 127.0.0.1:14550, where a ground station listens
(``mavutil.mavlink_connection("udpin:127.0.0.1:14550")``); the link answers whoever talks back.
Any address but loopback needs ``mavlink_allow_remote``. There is no thread: ``service`` is called
in the firmware's idle time and does a bounded amount of work (datagrams read, parameters sent),
so a flood cannot take the control cycle's time. Garbage is parsed robustly and counted.

* HEARTBEAT and SYS_STATUS at 1 Hz; LOCAL_POSITION_NED, ATTITUDE and NAMED_VALUE_FLOAT
  (e1 e2 e3, k1 k2 k3, F̂1 F̂2) at ``mavlink_telemetry_hz``; STATUSTEXT on mode changes and faults.
* Parameters: PARAM_REQUEST_LIST (one list at a time, paced), PARAM_REQUEST_READ by name or index,
  PARAM_SET checked for type, range and "not while RUNNING"; a refused set is answered with the
  unchanged value and a STATUSTEXT that says why. Sets are applied between cycles.
* COMMAND_LONG → COMMAND_ACK: COMPONENT_ARM_DISARM, MISSION_START (start the trajectory),
  PREFLIGHT_REBOOT_SHUTDOWN with param1 = 1 (reset from FAULT); anything else: UNSUPPORTED.
* Optional MAVLink 2 signing (``load_signing_key``): outgoing packets are signed; PARAM_SET and
  COMMAND_LONG are obeyed only when signed with the key (others are dropped and counted), every
  other message is accepted signed or not, so that ground stations without the key still see the
  vehicle. One signing state serves all datagrams, so pymavlink's replay check spans them.
* Standard modes: the safety states by name — AVAILABLE_MODES (one per state, on
  MAV_CMD_REQUEST_MESSAGE), CURRENT_MODE with each HEARTBEAT and on a change,
  AVAILABLE_MODES_MONITOR at 1 Hz — so a ground station that knows them shows INIT … FAULT rather
  than guessing from a dialect's custom-mode table (MAVProxy's rover table calls 2 "LEARNING").
  These messages are in MAVLink's development dialect, a superset of common: the link speaks it.
* MAVLink FTP: the firmware has no file system; every FILE_TRANSFER_PROTOCOL request is answered at
  once with a NAK (UnknownCommand), so a ground station that tries FTP first (MAVProxy's
  ``param fetch``) falls back to PARAM_REQUEST_LIST without waiting for its FTP timeout.
"""

from __future__ import annotations

import functools
import math
import socket
import struct
from collections.abc import Callable
from dataclasses import dataclass


class _LazyDialect:
    """pymavlink's MAVLink 2 ``development`` dialect, imported at the first name read from it: a
    firmware with MAVLink off starts without it (its import costs ~40 ms of every process start).
    The dialect's names are then copied in, so later reads are plain attribute reads."""

    def __getattr__(self, name: str):
        from pymavlink.dialects.v20 import development

        self.__dict__.update(vars(development))
        return getattr(development, name)


mav2 = _LazyDialect()

MAX_DATAGRAMS_PER_SERVICE = 16


@functools.cache
def _signed_only() -> frozenset[int]:
    """The messages accepted signed only (with a signing key)."""
    return frozenset({mav2.MAVLINK_MSG_ID_PARAM_SET, mav2.MAVLINK_MSG_ID_COMMAND_LONG})


# signing time stamps count 10 µs since 2015-01-01 00:00:00 UTC
SIGNING_EPOCH_S = 1420070400


def load_signing_key(path: str) -> bytes:
    """A 32-byte signing key from a file of 32 raw bytes or 64 hex digits; ValueError otherwise."""
    try:
        raw = open(path, "rb").read()
    except OSError as exc:
        raise ValueError(f"MAVLink signing key {path}: {exc.strerror or exc}") from None
    text = raw.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (ValueError, UnicodeDecodeError):
            pass
    if len(raw) == 32:
        return raw
    raise ValueError(f"MAVLink signing key {path}: need 32 raw bytes or 64 hex digits, got {len(raw)} bytes")
PARAMS_PER_SERVICE = 10


@dataclass
class Param:
    """One tunable: ``get()`` its value, ``set(v)`` applies it; range inclusive; INT32 or REAL32."""

    name: str
    get: Callable[[], float]
    set: Callable[[float], None]
    lo: float
    hi: float
    integer: bool = False
    locked_while_running: bool = False

    @property
    def mav_type(self) -> int:
        return mav2.MAV_PARAM_TYPE_INT32 if self.integer else mav2.MAV_PARAM_TYPE_REAL32


@dataclass
class VehicleState:
    mode: str            # the safety machine's mode
    armed: bool
    pose: tuple[float, float, float]
    velocity: tuple[float, float]
    errors: tuple[float, float, float]
    gains: tuple[float, float, float]
    f_hat: tuple[float, float]
    cause: str | None


@functools.cache
def _system_status() -> dict[str, int]:
    """HEARTBEAT's system_status of each firmware mode."""
    return {"INIT": mav2.MAV_STATE_BOOT, "READY": mav2.MAV_STATE_STANDBY, "RUNNING": mav2.MAV_STATE_ACTIVE,
            "STOPPING": mav2.MAV_STATE_ACTIVE, "STOPPED": mav2.MAV_STATE_POWEROFF, "FAULT": mav2.MAV_STATE_CRITICAL}


CUSTOM_MODE = {name: i for i, name in enumerate(("INIT", "READY", "RUNNING", "STOPPING", "STOPPED", "FAULT"))}
FTP_NAK, FTP_ERR_UNKNOWN_COMMAND = 129, 7
FTP_HEADER = "<HBBBBBBI"   # seq, session, opcode, size, req_opcode, burst_complete, padding, offset


def _valid(msg) -> bool:
    kind = msg.get_type()
    return kind != "BAD_DATA" and not kind.startswith("UNKNOWN")


class MavlinkLink:
    """The UDP endpoint and the protocol handlers."""

    def __init__(self, address: str, port: int, allow_remote: bool, system_id: int, component_id: int,
                 telemetry_hz: float, params: list[Param], state: Callable[[], VehicleState],
                 command: Callable[[int, float], int], log: Callable[[str, str], None],
                 signing_key: bytes | None = None) -> None:
        if not allow_remote and not address.startswith("127."):
            raise ValueError(f"MAVLink address {address} is not loopback: set firmware.mavlink_allow_remote")
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("0.0.0.0" if allow_remote else "127.0.0.1", 0))
        self.sock.setblocking(False)
        self.target = (address, port)
        self.mav = mav2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._rx_signing: mav2.MAVLinkSigning | None = None
        if signing_key is not None:
            import time

            now = int((time.time() - SIGNING_EPOCH_S) * 1e5)
            self.mav.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = now
            self._rx_signing = mav2.MAVLinkSigning()
            self._rx_signing.secret_key = signing_key
            self._rx_signing.timestamp = now
            self._rx_signing.allow_unsigned_callback = lambda _mav, msg_id: msg_id not in _signed_only()
        self.params = params
        self.by_name = {p.name: i for i, p in enumerate(params)}
        self.state, self.command, self.log = state, command, log
        self.telemetry_period_ns = int(1e9 / telemetry_hz)
        self._next_hb = self._next_telemetry = 0
        self._listing: int | None = None  # next index of a PARAM_REQUEST_LIST in progress
        self._statustext: list[tuple[int, str]] = []
        self._text_id = 0
        self._t0_ns: int | None = None
        self._last_mode: str | None = None
        self.system_id = system_id
        self.counters = {"rx": 0, "tx": 0, "bad_data": 0, "signature_rejected": 0, "list_requests_ignored": 0,
                         "refused_sets": 0, "accepted_sets": 0, "commands": 0, "unsupported": 0, "ftp_nak": 0}

    # ----------------------------------------------------------------- sending
    def _send(self, msg) -> None:
        try:
            self.sock.sendto(msg.pack(self.mav), self.target)
            self.counters["tx"] += 1
        except OSError:
            pass  # nobody listening (ECONNREFUSED on loopback): telemetry is best effort

    def statustext(self, severity: int, text: str) -> None:
        """Queue a STATUSTEXT; texts over 50 characters go out in MAVLink 2 chunks (id, chunk_seq)."""
        self._statustext.append((severity, text))

    def _param_value(self, index: int) -> None:
        p = self.params[index]
        self._send(self.mav.param_value_encode(p.name.encode(), float(p.get()), p.mav_type, len(self.params), index))

    # ----------------------------------------------------------------- receiving
    def _handle(self, msg) -> None:
        kind = msg.get_type()
        if not _valid(msg):
            self.counters["bad_data"] += 1
        elif kind == "PARAM_REQUEST_LIST":
            if self._listing is None:
                self._listing = 0
            else:
                self.counters["list_requests_ignored"] += 1
        elif kind == "PARAM_REQUEST_READ":
            name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id
            index = msg.param_index if msg.param_index >= 0 else self.by_name.get(name, -1)
            if 0 <= index < len(self.params):
                self._param_value(index)
        elif kind == "PARAM_SET":
            self._param_set(msg)
        elif kind == "FILE_TRANSFER_PROTOCOL":
            self._ftp_nak(msg)
        elif kind == "COMMAND_LONG":
            self.counters["commands"] += 1
            if msg.command == mav2.MAV_CMD_REQUEST_MESSAGE and int(msg.param1) in (
                    mav2.MAVLINK_MSG_ID_AVAILABLE_MODES, mav2.MAVLINK_MSG_ID_CURRENT_MODE):
                self._send(self.mav.command_ack_encode(msg.command, mav2.MAV_RESULT_ACCEPTED))
                if int(msg.param1) == mav2.MAVLINK_MSG_ID_AVAILABLE_MODES:
                    self._available_modes(int(msg.param2))
                else:
                    self._current_mode(self.state().mode)
                return
            result = self.command(msg.command, msg.param1)
            if result == mav2.MAV_RESULT_UNSUPPORTED:
                self.counters["unsupported"] += 1
            self._send(self.mav.command_ack_encode(msg.command, result))

    def _ftp_nak(self, msg) -> None:
        """Answer an FTP request addressed to us with NAK UnknownCommand (seq + 1, same session)."""
        if msg.target_system not in (0, self.system_id):
            return
        payload = bytes(msg.payload)
        if len(payload) < struct.calcsize(FTP_HEADER):
            self.counters["bad_data"] += 1
            return
        seq, session, opcode = struct.unpack_from("<HBB", payload)
        reply = struct.pack(FTP_HEADER, (seq + 1) & 0xFFFF, session, FTP_NAK, 1, opcode, 0, 0, 0)
        reply += bytes([FTP_ERR_UNKNOWN_COMMAND])
        self.counters["ftp_nak"] += 1
        self._send(self.mav.file_transfer_protocol_encode(0, msg.get_srcSystem(), msg.get_srcComponent(),
                                                          reply.ljust(251, b"\0")))

    def _available_modes(self, index: int) -> None:
        """AVAILABLE_MODES for the state ``index`` (1-based), or for every state when 0."""
        names = list(CUSTOM_MODE)
        # no state is entered by a mode-set command (arm, MISSION_START and reset drive the machine)
        not_selectable = mav2.MAV_MODE_PROPERTY_NOT_USER_SELECTABLE
        for i, name in enumerate(names, start=1):
            if index in (0, i):
                self._send(self.mav.available_modes_encode(len(names), i, mav2.MAV_STANDARD_MODE_NON_STANDARD,
                                                           CUSTOM_MODE[name], not_selectable, name.encode()))

    def _current_mode(self, mode: str) -> None:
        custom = CUSTOM_MODE.get(mode, 0)
        self._send(self.mav.current_mode_encode(mav2.MAV_STANDARD_MODE_NON_STANDARD, custom, custom))

    def _param_set(self, msg) -> None:
        name = msg.param_id.rstrip("\x00")
        index = self.by_name.get(name)
        if index is None:
            self.counters["refused_sets"] += 1
            self.statustext(mav2.MAV_SEVERITY_WARNING, f"param {name}: no such parameter")
            return
        p = self.params[index]
        value = msg.param_value
        why = None
        if msg.param_type != p.mav_type:
            why = f"type {msg.param_type}, expected {p.mav_type}"
        elif not math.isfinite(value) or not p.lo <= value <= p.hi:
            why = f"{value:g} outside [{p.lo:g}, {p.hi:g}]"
        elif p.integer and value != int(value):
            why = f"{value:g} is not an integer"
        elif p.locked_while_running and self.state().mode == "RUNNING":
            why = "cannot change while RUNNING"
        if why is None:
            try:
                p.set(int(value) if p.integer else value)
            except ValueError as exc:
                why = str(exc)
        if why is None:
            self.counters["accepted_sets"] += 1
            self.log("info", f"param {name} = {value:g}")
        else:
            self.counters["refused_sets"] += 1
            self.statustext(mav2.MAV_SEVERITY_WARNING, f"{name} refused: {why}")
            self.log("warning", f"param {name} = {value:g} refused: {why}")
        self._param_value(index)  # the value in force: the new one, or the unchanged one

    # ----------------------------------------------------------------- the idle-time service
    def service(self, now_ns: int) -> None:
        """Read at most a few datagrams, answer, and send what is due. Never raises."""
        if self._t0_ns is None:
            self._t0_ns = now_ns
        for _ in range(MAX_DATAGRAMS_PER_SERVICE):
            try:
                data, addr = self.sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            self.counters["rx"] += 1
            # a datagram holds whole packets: a fresh parser each, so that a truncated datagram cannot
            # swallow the next one
            parser = mav2.MAVLink(None)
            parser.robust_parsing = True
            if self._rx_signing is not None:
                parser.signing = self._rx_signing
            try:
                messages = parser.parse_buffer(data) or []
            except Exception:  # pymavlink raises on some malformed frames even when robust
                self.counters["bad_data"] += 1
                continue
            if any(_valid(m) for m in messages):
                # answer whoever talks MAVLink to us; garbage, and packets of unknown ids (whose CRC
                # cannot be checked), do not redirect the link
                self.target = addr
            for msg in messages:
                try:
                    self._handle(msg)
                except Exception:
                    self.counters["bad_data"] += 1
        if self._rx_signing is not None:
            self.counters["signature_rejected"] = self._rx_signing.reject_count
        if self._listing is not None:
            end = min(len(self.params), self._listing + PARAMS_PER_SERVICE)
            for i in range(self._listing, end):
                self._param_value(i)
            self._listing = None if end >= len(self.params) else end
        while self._statustext:
            sev, text = self._statustext.pop(0)
            raw = text.encode()[:50 * 8]
            if len(raw) <= 50:
                self._send(self.mav.statustext_encode(sev, raw))
                continue
            self._text_id = self._text_id % 65535 + 1
            for seq, start in enumerate(range(0, len(raw), 50)):
                self._send(self.mav.statustext_encode(sev, raw[start:start + 50], self._text_id, seq))
        if now_ns >= self._next_hb:
            self._next_hb = now_ns + 1_000_000_000
            self._heartbeat()
        else:
            mode = self.state().mode
            if mode != self._last_mode:  # a state change is told at once, not at the next heartbeat
                self._last_mode = mode
                self._current_mode(mode)
        if now_ns >= self._next_telemetry:
            self._next_telemetry = now_ns + self.telemetry_period_ns
            self._telemetry(now_ns)

    def _heartbeat(self) -> None:
        s = self.state()
        base = mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav2.MAV_MODE_FLAG_SAFETY_ARMED if s.armed else 0)
        self._send(self.mav.heartbeat_encode(mav2.MAV_TYPE_GROUND_ROVER, mav2.MAV_AUTOPILOT_GENERIC, base,
                                             CUSTOM_MODE.get(s.mode, 0), _system_status().get(s.mode, 0)))
        self._last_mode = s.mode
        self._current_mode(s.mode)
        self._send(self.mav.available_modes_monitor_encode(0))  # the set of modes never changes
        healthy = 0 if s.mode == "FAULT" else 0xFFFFFFFF
        self._send(self.mav.sys_status_encode(0, 0, healthy & 0x3FFFFFFF, 0, 0, -1, -1, 0, 0, 0, 0, 0, 0))

    def _telemetry(self, now_ns: int) -> None:
        s = self.state()
        t_ms = (now_ns - self._t0_ns) // 1_000_000 & 0xFFFFFFFF
        x, y, th = s.pose
        v, w = s.velocity
        # NED from the bench's x-forward/y-left world: north = x, east = −y, yaw measured clockwise
        self._send(self.mav.local_position_ned_encode(t_ms, x, -y, 0.0, v * math.cos(th), -v * math.sin(th), 0.0))
        self._send(self.mav.attitude_encode(t_ms, 0.0, 0.0, -th, 0.0, 0.0, -w))
        for name, value in (("e1", s.errors[0]), ("e2", s.errors[1]), ("e3", s.errors[2]), ("k1", s.gains[0]),
                            ("k2", s.gains[1]), ("k3", s.gains[2]), ("fhat1", s.f_hat[0]), ("fhat2", s.f_hat[1])):
            self._send(self.mav.named_value_float_encode(t_ms, name.encode(), float(value)))

    def close(self) -> None:
        self.sock.close()
