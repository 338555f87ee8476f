"""``wmr-hil export``: the raw frames of a run as candump .log, Vector ASC or BLF (python-can writers)."""

from __future__ import annotations

import io
from pathlib import Path

import can

from runlog.reader import read_topics

FORMATS = {"candump": ".log", "asc": ".asc", "blf": ".blf"}


def export_frames(run: str | Path, out: str | Path, fmt: str, source: str = "plant", channel: str = "can0") -> int:
    """Write every frame the ``source`` process saw; returns the number written.

    Time stamps: the monotonic clock of the run, in seconds (candump's and ASC's time base is
    whatever the log carries; both tools show relative times).
    """
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {', '.join(FORMATS)}, not {fmt!r}")
    topics, _ = read_topics(run, {"/can/frames"})
    records = [r for r in topics.get("/can/frames", []) if r.get("source") == source]
    if not records:
        raise ValueError(f"{run}: no /can/frames messages from the {source} in this run")
    writer_cls = {"candump": can.CanutilsLogWriter, "asc": can.ASCWriter, "blf": can.BLFWriter}[fmt]
    writer = writer_cls(str(out), channel=channel) if fmt != "blf" else writer_cls(str(out), channel=1)
    n = 0
    try:
        for r in records:
            st = r["header"]["stamp"]
            writer.on_message_received(can.Message(
                timestamp=st["sec"] + st["nsec"] * 1e-9, arbitration_id=r["id"], is_extended_id=r["is_extended"],
                is_error_frame=r["is_error"], is_remote_frame=r["is_rtr"], dlc=r["dlc"], data=bytes(r["data"]),
                is_rx=r["direction"] == "rx", channel=channel))
            n += 1
    finally:
        writer.stop()
    return n


def frames_from_log(path: str | Path) -> tuple[list, int]:
    """WireFrames of a candump/ASC/BLF log and the number of lines that could not be read."""
    from tools.analysis.timing import WireFrame

    p = Path(path)
    if not p.exists():
        raise ValueError(f"{p}: no such file")
    bad = 0
    frames = []
    if p.suffix == ".log":  # candump: python-can's reader line by line, so a garbage line costs one line
        for line in p.read_text(errors="replace").splitlines():
            if not line.strip():
                continue
            try:
                msg = next(iter(can.CanutilsLogReader(io.StringIO(line))))
            except Exception:
                bad += 1
                continue
            frames.append(WireFrame(int(msg.timestamp * 1e9), msg.arbitration_id, msg.dlc, msg.is_error_frame,
                                    msg.is_extended_id))
        return frames, bad
    try:
        for msg in can.LogReader(str(p)):
            frames.append(WireFrame(int(msg.timestamp * 1e9), msg.arbitration_id, msg.dlc, msg.is_error_frame,
                                    msg.is_extended_id))
    except Exception as exc:
        raise ValueError(f"{p}: not a readable CAN log ({type(exc).__name__}: {exc})") from None
    return frames, bad
