"""The live wing's command: ``replay`` (a recorded run served as if live).

``--live`` of ``bench`` and ``firmware`` is added by their own parsers (:func:`tools.live.options.add_live_args`).
"""

from __future__ import annotations

import argparse


def cmd_replay(args: argparse.Namespace) -> int:
    from tools.live.replay import cmd_replay as replay

    return replay(args)


def add_parsers(sub) -> None:
    rp = sub.add_parser("replay", help="serve a recorded run.mcap to Foxglove as if live")
    rp.add_argument("run", help="RUN.mcap")
    rp.add_argument("--speed", type=float, default=1.0, help="playback speed (2 = twice as fast as recorded)")
    rp.add_argument("--wait", type=float, default=30.0, help="seconds to wait for a viewer before playing")
    rp.add_argument("--live-port", type=int, default=8765, help="port of the live view (default 8765)")
    rp.add_argument("--live-host", help="bind to this address instead of 127.0.0.1 (explicit opt-in)")
    rp.add_argument("--live-legacy-port", type=int, metavar="PORT", help="also serve foxglove.websocket.v1 here")
    rp.add_argument("--bitrate", type=float, default=1e6, help="bit rate for the bus load [bit/s]")
    rp.set_defaults(func=cmd_replay)
