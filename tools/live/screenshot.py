"""The README's screenshot of the Foxglove layout, taken of a real viewer showing a real run.

A docs tool, not a CI step: ``python -m tools.live.screenshot`` installs what it needs itself —
Debian's ``chromium`` (apt-get, when no chromium is on PATH) and, into a cache directory outside
the repo (``$WMR_HIL_VIEWER_CACHE``, default ``~/.cache/wmr-hil/foxglove-studio``), the npm packages
``@foxglove/studio-base@1.48.0`` (the last open-source Foxglove Studio, MPL-2.0: its prebuilt
bundle), ``react``/``react-dom`` 17 and ``puppeteer-core``. It records a 20 s bench run (or takes
``--mcap``), serves the viewer page of docs/foxglove/viewer/, the layout docs/foxglove/wmr-hil.json
and the run over HTTP (with range requests, which Foxglove's remote-file source reads MCAP by) on
127.0.0.1 only, opens the run seeked to its end in headless chromium and screenshots each tab.

``--live-bench SECONDS`` instead opens the viewer on a ``foxglove-websocket`` connection first, then
starts ``wmr-hil bench --live --live-legacy-port PORT`` (lockstep: the browser's load on a small
host does not fault the run) which the viewer connects to — Studio 1.48 speaks
``foxglove.websocket.v1``, which the bench's relay serves — and shoots as the run ends
(``screenshot-live*.png``).
``--live ws://127.0.0.1:PORT`` opens a live server already running.
"""

from __future__ import annotations

import argparse
import datetime as dt
import http.server
import os
import re
import shutil
import socket
import subprocess
import sys
import tarfile
import tempfile
import threading
from pathlib import Path
from typing import ClassVar

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs" / "foxglove"
STUDIO = "@foxglove/studio-base@1.48.0"
NPM = ("react@17.0.2", "react-dom@17.0.2", "puppeteer-core@23")
TABS = ("Paper Figs. 3-6", "Timing, torques, logs")


def cache_dir() -> Path:
    return Path(os.environ.get("WMR_HIL_VIEWER_CACHE", Path.home() / ".cache" / "wmr-hil" / "foxglove-studio"))


def ensure_chromium() -> str:
    """The chromium executable, installed with apt-get when there is none."""
    for name in ("chromium", "chromium-browser"):
        if path := shutil.which(name):
            return path
    subprocess.run(["apt-get", "install", "-y", "-qq", "chromium"], check=True)
    return shutil.which("chromium") or sys.exit("layout_screenshot: apt-get installed no chromium")


def ensure_npm(cache: Path) -> Path:
    """The cache with studio-base unpacked in ``studio-base/`` and the npm packages in ``node_modules/``."""
    cache.mkdir(parents=True, exist_ok=True)
    if not (cache / "node_modules" / "puppeteer-core").is_dir():
        if not (cache / "package.json").exists():
            (cache / "package.json").write_text('{"name": "wmr-hil-viewer", "private": true}\n')
        subprocess.run(["npm", "install", "--no-audit", "--no-fund", "--silent", *NPM], cwd=cache, check=True)
    studio = cache / "studio-base"
    if not (studio / "assets" / "index.js").exists():
        # npm pack, not install: the bundle is self-contained, its dev dependencies are not needed
        out = subprocess.run(["npm", "pack", "--silent", STUDIO], cwd=cache, check=True,
                             capture_output=True, text=True).stdout.split()[-1]
        with tarfile.open(cache / out) as tar:
            tar.extractall(cache / "unpacked", filter="data")
        shutil.rmtree(studio, ignore_errors=True)
        (cache / "unpacked" / "package").rename(studio)
        (cache / out).unlink()
    return cache


class _Handler(http.server.SimpleHTTPRequestHandler):
    """Static files by URL prefix, with single ``Range: bytes=a-b`` requests answered 206."""

    routes: ClassVar[dict[str, Path]] = {}

    def translate_path(self, path: str) -> str:
        path = path.split("?", 1)[0]
        for prefix, target in self.routes.items():
            if path == prefix or (prefix.endswith("/") and path.startswith(prefix)):
                return str(target / path[len(prefix):]) if prefix.endswith("/") else str(target)
        return str(DOCS / "viewer" / path.lstrip("/"))

    def send_head(self):
        path = self.translate_path(self.path)
        m = re.fullmatch(r"bytes=(\d*)-(\d*)", self.headers.get("Range", ""))
        self._left = None
        if not m or not os.path.isfile(path):
            return super().send_head()
        size = os.path.getsize(path)
        start = int(m[1]) if m[1] else max(0, size - int(m[2] or 0))
        end = min(int(m[2]), size - 1) if (m[1] and m[2]) else size - 1
        f = open(path, "rb")
        f.seek(start)
        self.send_response(206)
        self.send_header("Content-Type", self.guess_type(path))
        self.send_header("Content-Range", f"bytes {start}-{end}/{size}")
        self.send_header("Content-Length", str(end - start + 1))
        self.end_headers()
        self._left = end - start + 1
        return f

    def copyfile(self, source, outputfile):
        if self._left is None:
            return super().copyfile(source, outputfile)
        while self._left > 0 and (buf := source.read(min(self._left, 1 << 16))):
            outputfile.write(buf)
            self._left -= len(buf)

    def end_headers(self):
        self.send_header("Accept-Ranges", "bytes")
        super().end_headers()

    def log_message(self, *args):
        pass


class _Server(http.server.ThreadingHTTPServer):
    def handle_error(self, request, client_address):
        if not isinstance(sys.exc_info()[1], ConnectionError):  # the viewer cancels reads it no longer needs
            super().handle_error(request, client_address)


def serve(routes: dict[str, Path]) -> http.server.ThreadingHTTPServer:
    """An HTTP server on 127.0.0.1 (a free port) in a daemon thread."""
    handler = type("Handler", (_Handler,), {"routes": routes})
    handler.extensions_map = {**_Handler.extensions_map, ".wasm": "application/wasm", ".js": "text/javascript"}
    server = _Server(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


def end_time(mcap: Path) -> str:
    """RFC 3339 of the run's last message (log time), for the viewer's ``time`` deep link."""
    from mcap.reader import make_reader

    with open(mcap, "rb") as f:
        ns = make_reader(f).get_summary().statistics.message_end_time - 1_000_000
    t = dt.datetime.fromtimestamp(ns // 1_000_000_000, dt.UTC)
    return t.strftime("%Y-%m-%dT%H:%M:%S") + f".{ns % 1_000_000_000:09d}Z"


def record(out: Path, duration: float) -> Path:
    subprocess.run([sys.executable, "-m", "tools.cli", "bench", "--duration", str(duration), "--out", str(out),
                    "--quiet"], cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    return out / "run.mcap"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.live.screenshot", description=__doc__.split("\n\n")[0])
    ap.add_argument("--mcap", type=Path, help="a recorded run.mcap (default: record a bench run)")
    ap.add_argument("--duration", type=float, default=20.0, help="trajectory time of the recorded run [s]")
    ap.add_argument("--live", metavar="WS_URL", help="open this live server (ws://127.0.0.1:PORT) instead")
    ap.add_argument("--live-bench", type=float, metavar="SECONDS",
                    help="run a bench with --live for SECONDS (trajectory time) and shoot the viewer watching it")
    ap.add_argument("--live-tab", type=int, choices=(0, 1), default=1,
                    help="the tab a live shot shows: 0 the paper's figures, 1 timing (default)")
    ap.add_argument("--out", type=Path, default=DOCS / "screenshot.png",
                    help="the PNG (a recorded run's timing tab with --both: the same name + -timing)")
    ap.add_argument("--both", action="store_true", help="a recorded run: the timing tab too")
    ap.add_argument("--wait", type=float, default=30.0, help="seconds to let the viewer load before the shots")
    args = ap.parse_args(argv)
    chromium = ensure_chromium()
    cache = ensure_npm(cache_dir())
    with tempfile.TemporaryDirectory(prefix="wmr-hil-shot-") as tmp:
        routes = {"/assets/": cache / "studio-base" / "assets", "/react/": cache / "node_modules" / "react",
                  "/react-dom/": cache / "node_modules" / "react-dom", "/layout.json": DOCS / "wmr-hil.json"}
        bench = None
        if args.live_bench:
            with socket.socket() as probe:   # a free port for the relay, known before the viewer opens
                probe.bind(("127.0.0.1", 0))
                legacy_port = probe.getsockname()[1]
            args.live = f"ws://127.0.0.1:{legacy_port}"
            if args.out == DOCS / "screenshot.png":
                args.out = DOCS / "screenshot-live.png"
        if args.live:
            if not re.match(r"wss?://(127\.0\.0\.1|localhost)[:/]", args.live):
                ap.error("--live: a loopback address only")
            query = f"ds=foxglove-websocket&ds.url={args.live}"
        else:
            mcap = args.mcap or record(Path(tmp) / "run", args.duration)
            routes["/run.mcap"] = mcap.resolve()
            query = None
        server = serve(routes)
        base = f"http://127.0.0.1:{server.server_port}"
        if query is None:
            query = f"ds=remote-file&ds.url={base}/run.mcap&time={end_time(mcap)}"
        second = args.out.with_name(args.out.stem + "-timing" + args.out.suffix)
        env = {**os.environ, "CHROMIUM": chromium, "PUPPETEER_CORE": str(cache / "node_modules" / "puppeteer-core")}
        # a recorded run: the paper's tab (and the timing tab with --both); a live one: the tab --live-tab
        # names, open while the run streams
        shots = ([str(args.out)] + ([f"{second}={TABS[1]}"] if args.both else []) if not args.live
                 else [f"{args.out}={TABS[args.live_tab]}"])
        cmd = ["node", str(DOCS / "viewer" / "shot.js"), f"{base}/index.html?{query}", str(int(args.wait * 1000)),
               *shots]
        try:
            if not args.live_bench:
                p = subprocess.run(cmd, env=env)
            else:
                p = subprocess.Popen(cmd, env={**env, "SHOT_TRIGGER": "1"}, stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True)
                for line in p.stdout:   # the page loaded and connecting (it retries every 3 s)
                    print(line, end="")
                    if line.strip() == "ready":
                        break
                bench = subprocess.Popen(
                    [sys.executable, "-m", "tools.cli", "bench", "--mode", "lockstep", "--rate", "500", "--duration",
                     str(args.live_bench), "--quiet", "--live", "--live-port", "0", "--live-legacy-port",
                     str(legacy_port), "--live-wait", "60", "--out", str(Path(tmp) / "live")],
                    cwd=ROOT, stdout=subprocess.PIPE, text=True)  # held until Studio (retrying every 3 s) subscribes
                for line in bench.stdout:   # "run: …" once the run is over (the viewer keeps what it was sent)
                    if line.startswith("run: "):
                        break
                p.stdin.write("shoot\n")
                p.stdin.flush()
                for line in p.stdout:
                    print(line, end="")
                p.wait()
        finally:
            server.shutdown()
            if bench is not None:
                bench.communicate(timeout=120)   # the rest of its output; it stops its server itself
    return p.returncode


if __name__ == "__main__":
    sys.exit(main())
