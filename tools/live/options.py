"""The live view's command-line options, apart from its server: every bench, plant and firmware
parser takes them, and a process started without ``--live`` never imports the server (asyncio and
the WebSocket code: some 30 ms of CPU at each start)."""

from __future__ import annotations

DEFAULT_PORT = 8765


def add_live_args(p) -> None:
    """--live, --live-port, --live-host on an argparse parser."""
    p.add_argument("--live", action="store_true",
                   help=f"serve the run to Foxglove while it runs (ws://127.0.0.1:{DEFAULT_PORT})")
    p.add_argument("--live-port", type=int, default=DEFAULT_PORT,
                   help=f"port of the live view (default {DEFAULT_PORT})")
    p.add_argument("--live-host", help="bind the live view to this address instead of 127.0.0.1 (explicit opt-in)")
    p.add_argument("--live-legacy-port", type=int, metavar="PORT",
                   help="also serve viewers that speak foxglove.websocket.v1 only (Foxglove Studio 1.x, older "
                        "Lichtblick) on this port, relayed (0: a free port)")


def add_live_wait_arg(p) -> None:
    """--live-wait on the bench's parser (the firmware's own server has no start to hold)."""
    p.add_argument("--live-wait", type=float, default=0.0, metavar="SECONDS",
                   help="with --live: hold the start until a viewer subscribes, at most SECONDS (then start anyway)")


def live_bind(args) -> tuple[str, int, bool]:
    """(host, port, allow_remote) from --live-host/--live-port: only a named host may be non-loopback."""
    host = getattr(args, "live_host", None)
    return (host or "127.0.0.1", args.live_port, host is not None)
