"""``wmr-hil doctor``: what this host offers the bench, and the rates it can hold.

Checks (each a line, none needs root to answer): kernel CAN (AF_CAN sockets, vcan interfaces),
PREEMPT_RT, SCHED_FIFO and mlockall permission (tried on this process and undone), CPU count and
isolation, the kernel's real-time throttling; then, unless ``--quick``, a short ``cyclictest`` at the
chosen rate (Debian rt-tests). From cyclictest's latencies it judges each control rate:

* held when the wake latency p99 is within a quarter period (the cycle still ends in time), and
* the tolerance that needs: the host's longest stall (cyclictest max) plus two periods — a loss
  window (``firmware.tpdo_loss_ms``, drive watchdogs) at least that long rides through the host
  instead of faulting on it (docs/supervision.md).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import math
import os
import platform
import shutil
import socket
import subprocess
from pathlib import Path

RATES_HZ = (250.0, 500.0, 1000.0, 2000.0)


def _read(path: str) -> str | None:
    try:
        return Path(path).read_text(encoding="utf-8").strip()
    except OSError:
        return None


def kernel_can() -> dict:
    """AF_CAN raw sockets available, and the vcan interfaces up."""
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        s.close()
        ok, why = True, "AF_CAN sockets work"
    except (OSError, AttributeError) as exc:
        ok, why = False, f"no AF_CAN ({getattr(exc, 'strerror', None) or exc}): the bench uses udp_multicast"
    vcans = []
    net = Path("/sys/class/net")
    if net.is_dir():
        for dev in sorted(net.iterdir()):
            if _read(str(dev / "type")) == "280":  # ARPHRD_CAN
                vcans.append(dev.name)
    return {"ok": ok, "detail": why, "interfaces": vcans}


def preempt_rt() -> dict:
    version = platform.version()
    rt = _read("/sys/kernel/realtime") == "1" or "PREEMPT_RT" in version
    model = "PREEMPT_RT" if rt else next((m for m in ("PREEMPT_DYNAMIC", "PREEMPT") if m in version), "none")
    return {"ok": rt, "detail": f"{platform.release()} ({model})"}


def sched_fifo_permission(priority: int = 1) -> dict:
    """Try SCHED_FIFO on this thread and go back to what it had."""
    try:
        policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    except OSError as exc:
        return {"ok": False, "detail": f"cannot read the scheduler: {exc}"}
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as exc:
        limit = _rtprio_limit()
        return {"ok": False, "detail": f"refused ({exc.strerror or exc}; RLIMIT_RTPRIO {limit}): run as root or "
                                       "grant CAP_SYS_NICE / an rtprio limit"}
    os.sched_setscheduler(0, policy, param)
    return {"ok": True, "detail": "granted"}


def _rtprio_limit() -> str:
    import resource

    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    return "unlimited" if soft == resource.RLIM_INFINITY else str(soft)


def mlockall_permission() -> dict:
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    if libc.mlockall(1) == 0:  # MCL_CURRENT
        libc.munlockall()
        return {"ok": True, "detail": "granted"}
    return {"ok": False, "detail": f"refused ({os.strerror(ctypes.get_errno())}): raise RLIMIT_MEMLOCK or run as root"}


def cpus() -> dict:
    allowed = sorted(os.sched_getaffinity(0))
    isolated = _read("/sys/devices/system/cpu/isolated") or ""
    nohz = _read("/sys/devices/system/cpu/nohz_full") or ""
    runtime, period = _read("/proc/sys/kernel/sched_rt_runtime_us"), _read("/proc/sys/kernel/sched_rt_period_us")
    throttle = "off" if runtime == "-1" else (f"{int(runtime) / int(period) * 100:.0f} %" if runtime and period
                                              else "unknown")
    return {"ok": len(allowed) >= 2, "count": len(allowed), "allowed": allowed, "isolated": isolated or "none",
            "nohz_full": nohz or "none", "rt_throttling": throttle,
            "detail": f"{len(allowed)} CPUs (isolated: {isolated or 'none'}), real-time throttling {throttle}"
                      + ("" if len(allowed) >= 2 else ": plant and firmware share one CPU")}


def softirq_threads() -> dict:
    """The scheduling class of ksoftirqd/N: where the kernel defers network receive work under load. At
    SCHED_OTHER it competes with every busy process, so a loopback frame (udp_multicast) can wait for
    it for milliseconds while both bench processes run at SCHED_FIFO."""
    policies = set()
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        if (_read(str(proc / "comm")) or "").startswith("ksoftirqd/"):
            try:
                policies.add(os.sched_getscheduler(int(proc.name)))
            except OSError:
                continue
    names = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR"}
    fifo = bool(policies) and policies <= {os.SCHED_FIFO, os.SCHED_RR}
    shown = ", ".join(sorted(names.get(p, str(p)) for p in policies)) or "not found"
    return {"ok": fifo, "detail": f"ksoftirqd {shown}" + ("" if fifo else ": on a loaded host, frames over "
                                                          "udp_multicast may wait for it (a PREEMPT_RT kernel "
                                                          "or chrt -f on ksoftirqd helps)")}


def host_checks() -> dict:
    """Every check that takes no measurable time (< 0.1 s together)."""
    return {"can": kernel_can(), "preempt_rt": preempt_rt(), "sched_fifo": sched_fifo_permission(),
            "mlockall": mlockall_permission(), "cpus": cpus(), "softirq": softirq_threads()}


def one_line(checks: dict | None = None) -> str:
    """The host in one line (``wmr-hil bench --mode realtime`` prints it before starting)."""
    c = checks or host_checks()
    can = "CAN " + ("ok" + (f" ({', '.join(c['can']['interfaces'])})" if c["can"]["interfaces"] else "")
                    if c["can"]["ok"] else "none (udp_multicast)")
    return (f"host: kernel {c['preempt_rt']['detail']}, {c['cpus']['count']} CPUs (isolated: "
            f"{c['cpus']['isolated']}), SCHED_FIFO {'ok' if c['sched_fifo']['ok'] else 'refused'}, mlockall "
            f"{'ok' if c['mlockall']['ok'] else 'refused'}, RT throttling {c['cpus']['rt_throttling']}, "
            f"{c['softirq']['detail'].split(':')[0]}, {can}; "
            "'wmr-hil doctor' measures what rates it holds")


def cyclictest(period_us: int, seconds: float, priority: int = 80) -> dict:
    """One cyclictest thread at ``period_us`` for ``seconds``: latency percentiles [µs], the max, and
    how many wake-ups came later than one period (overruns). {"error": …} if it is not installed."""
    exe = shutil.which("cyclictest")
    if exe is None:
        return {"error": "cyclictest not installed (apt-get install -y rt-tests; make bench-deps)"}
    loops = max(1, int(seconds * 1e6 / period_us))
    hist_max = 10000
    try:
        out = subprocess.run([exe, "-q", "-m", "-t1", f"-p{priority}", f"-i{period_us}", f"-l{loops}", f"-h{hist_max}"],
                             capture_output=True, text=True, timeout=seconds * 3 + 30).stdout
    except (OSError, subprocess.TimeoutExpired) as exc:
        return {"error": f"cyclictest failed: {exc}"}
    hist: list[tuple[int, int]] = []
    max_us = overflows = None
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[0].isdigit() and parts[1].isdigit():
            if int(parts[1]):
                hist.append((int(parts[0]), int(parts[1])))
        elif line.startswith("# Max Latencies"):
            max_us = int(line.split(":")[1].split()[0])
        elif line.startswith("# Histogram Overflows"):
            overflows = int(line.split(":")[1].split()[0])
    n = sum(c for _, c in hist) + (overflows or 0)
    if not n:
        return {"error": f"cyclictest gave no histogram: {out[-300:]!r}"}

    def pct(q: float) -> float:
        target, seen = q * n, 0
        for v, c in hist:
            seen += c
            if seen >= target:
                return float(v)
        return float(max_us or hist_max)

    over = sum(c for v, c in hist if v > period_us) + (overflows or 0)
    return {"period_us": period_us, "loops": n, "p50": pct(0.5), "p99": pct(0.99), "p999": pct(0.999),
            "max": float(max_us if max_us is not None else hist[-1][0]), "overruns_of_one_period": over}


def judge_rates(lat: dict, window_ms: float, rates: tuple[float, ...] = RATES_HZ) -> list[dict]:
    """Per rate: held (p99 within a quarter period), the tolerance needed [ms] (max stall + 2 periods),
    and whether ``window_ms`` covers it."""
    out = []
    for rate in rates:
        period_us = 1e6 / rate
        need_ms = math.ceil((lat["max"] + 2 * period_us) / 100) / 10
        out.append({"rate_hz": rate, "holds": lat["p99"] <= period_us / 4, "tolerance_ms": need_ms,
                    "window_covers": need_ms <= window_ms})
    return out


def doctor(rate_hz: float, seconds: float, window_ms: float, quick: bool = False) -> dict:
    doc = {"checks": host_checks()}
    if not quick:
        lat = cyclictest(round(1e6 / rate_hz), seconds)
        doc["cyclictest"] = lat
        if "error" not in lat:
            doc["rates"] = judge_rates(lat, window_ms)
    return doc


def print_doctor(doc: dict, window_ms: float) -> None:
    c = doc["checks"]
    for key, label in (("can", "kernel CAN"), ("preempt_rt", "PREEMPT_RT"), ("sched_fifo", "SCHED_FIFO"),
                       ("mlockall", "mlockall"), ("cpus", "CPUs"), ("softirq", "softirq")):
        mark = "ok " if c[key]["ok"] else "-- "
        print(f"{mark}{label:11s} {c[key]['detail']}")
    lat = doc.get("cyclictest")
    if lat is None:
        return
    if "error" in lat:
        print(f"-- cyclictest  {lat['error']}")
        return
    print(f"ok cyclictest  {lat['loops']} wake-ups at {lat['period_us']} µs: p50/p99/p99.9/max "
          f"{lat['p50']:.0f}/{lat['p99']:.0f}/{lat['p999']:.0f}/{lat['max']:.0f} µs, "
          f"{lat['overruns_of_one_period']} later than one period")
    held = [r for r in doc["rates"] if r["holds"]]
    for r in doc["rates"]:
        print(f"   {r['rate_hz']:6.0f} Hz  {'holds' if r['holds'] else 'does not hold'} (p99 vs a quarter period); "
              f"needs a loss window >= {r['tolerance_ms']:g} ms "
              f"({'covered by' if r['window_covers'] else 'LONGER than'} firmware.tpdo_loss_ms = {window_ms:g})")
    ok = [f"{r['rate_hz']:g} Hz (tolerance {r['tolerance_ms']:g} ms)" for r in held if r["window_covers"]]
    print("this host holds: " + (", ".join(ok) if ok else "none of the rates tried"))
