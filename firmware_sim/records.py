"""The firmware's log records, built at drain time (``RunLog.write_later``) from the values the
cycle captured: controller state, reference, cycle timing, gaps (the Foxglove
poses are ``runlog.records``')."""

from __future__ import annotations

from runlog.records import kernel_rx_ns


def state_msg(t, out, v, w, x, y, th, tq, pr, pl) -> dict:
    return {"t": t, "e": [out.e1, out.e2, out.e3], "k": [out.k1, out.k2, out.k3], "v_c": [out.v_c, out.omega_c],
            "eta": [out.eta1, out.eta2], "f_hat": [out.f1, out.f2], "velocity": [v, w], "pose": [x, y, th],
            "tau": [out.tau_r, out.tau_l], "tau_q": list(tq), "torque_permille": [pr, pl]}


def ref_msg(t, ref) -> dict:
    return {"t": t, "x": ref.x, "y": ref.y, "theta": ref.theta, "v": ref.v, "omega": ref.omega}


def cycle_msg(k, deadline_ns, wake_ns, sync_ns, tpdo_rx, tpdo_stamps, rpdo_ns, compute_ns, miss, missing,
              age, late=(), rt_offset_ns=0) -> dict:
    """``late``: the TPDOs the cycle judged late, (node, read [ns], python-can receive stamp [s] (0:
    none), sample stamp [µs] or None) (``SampleIntake.late_taken``); ``rt_offset_ns``: realtime −
    monotonic, for the receive stamps."""
    msg = {"cycle": k, "deadline_ns": deadline_ns, "wake_ns": wake_ns, "sync_sent_ns": sync_ns,
           "tpdo_rx_ns": list(tpdo_rx), "tpdo_stamp_us": list(tpdo_stamps), "rpdo_sent_ns": rpdo_ns,
           "compute_ns": compute_ns,
           "wake_latency_ns": wake_ns - deadline_ns, "miss": miss, "missing_tpdo": list(missing)}
    if age is not None:   # lockstep, or no stamp: absent (runlog.schemas._optional)
        msg["sample_age_us"] = age
    if late:   # absent when none (runlog.schemas._optional)
        msg["late_tpdo"] = [_late_tpdo(node, rx, rx_stamp, stamp, rt_offset_ns) for node, rx, rx_stamp, stamp in late]
    return msg


def _late_tpdo(node: int, rx_ns: int, rx_stamp: float, stamp_us: int | None, rt_offset_ns: int) -> dict:
    rec = {"node": node, "rx_ns": rx_ns}
    if rx_stamp:
        rec["kernel_rx_ns"] = kernel_rx_ns(rx_stamp, rt_offset_ns)
    if stamp_us is not None:
        rec["stamp_us"] = stamp_us
    return rec


def gap_msg(record: dict) -> dict:
    """``/firmware/gap``: {t_ns, node, length_us, cycles_predicted, cause} (``supervisor.Gap``)."""
    return record
