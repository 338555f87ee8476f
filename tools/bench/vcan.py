"""``wmr-hil vcan up|down [NAME]``: create or remove a virtual SocketCAN interface."""

from __future__ import annotations

import os
import shutil
import subprocess

from wmr_hil_errors import WmrHilError


class VcanError(WmrHilError, RuntimeError):
    """One line: what is missing and the command that fixes it."""


def _run(cmd: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=30)


def _require_tools() -> None:
    if os.geteuid() != 0:
        raise VcanError("creating a vcan interface needs root: run 'sudo wmr-hil vcan up'")
    if shutil.which("ip") is None:
        raise VcanError("the 'ip' command is missing: apt-get install iproute2")


def vcan_up(name: str = "vcan0") -> str:
    """Load the modules, add and raise ``name``; returns what was done."""
    _require_tools()
    if shutil.which("modprobe"):
        mod = _run(["modprobe", "vcan"])
        _run(["modprobe", "can-raw"])
        if mod.returncode != 0 and not os.path.isdir("/sys/module/vcan"):
            raise VcanError(f"this kernel has no vcan module ({mod.stderr.strip() or 'modprobe failed'}); "
                            "install the kernel's modules package, or use --transport udp_multicast")
    if os.path.isdir(f"/sys/class/net/{name}"):
        done = f"{name} exists"
    else:
        add = _run(["ip", "link", "add", "dev", name, "type", "vcan"])
        if add.returncode != 0:
            err = add.stderr.strip()
            if "Unknown device type" in err:  # no modprobe here, or it could not load the module
                raise VcanError(f"this kernel has no vcan module ('ip link add dev {name} type vcan': {err}); "
                                "install the kernel's modules package, or use --transport udp_multicast")
            raise VcanError(f"'ip link add dev {name} type vcan' failed: {err}; use --transport udp_multicast")
        done = f"created {name}"
    up = _run(["ip", "link", "set", "up", name])
    if up.returncode != 0:
        raise VcanError(f"'ip link set up {name}' failed: {up.stderr.strip()}")
    return f"{done}, up"


def vcan_down(name: str = "vcan0") -> str:
    _require_tools()
    if not os.path.isdir(f"/sys/class/net/{name}"):
        return f"{name} does not exist"
    r = _run(["ip", "link", "delete", name])
    if r.returncode != 0:
        raise VcanError(f"'ip link delete {name}' failed: {r.stderr.strip()}")
    return f"deleted {name}"
