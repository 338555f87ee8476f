"""What the plant saw of a run, judged against the scenario's reference (for any master on the bus).

Time zero is the first SYNC at which the plant had every drive in OPERATION ENABLED (its truth
record of that SYNC); the reference is sampled at trajectory time τ = physics time − physics time at
time zero (the plant's holding brake keeps physics time at 0 until then, ``plant.hold_until_enabled``),
so a device under test is judged on the path it was given from the moment it could move the robot.

Fed in blocks, in log order per topic (:func:`tools.analysis.run.read_run` calls ``add`` and
``add_frames``), memory a few numbers per SYNC. Units: times in the records are monotonic ns
(frames, truth ``sample_time_ns``) or plant seconds (truth ``t``, injection ``t``); figures are µs
or ms as their names say.
"""

from __future__ import annotations

import numpy as np

from bus import cob_id
from controller.posture import posture_error
from controller.reference_config import build_reference
from tools.scenario import Scenario

TOPICS = ("/plant/truth", "/plant/injection")   # besides the plant's /can/frames
OPERATION_ENABLED = "OPERATION ENABLED"
# injections that act once from a plant time on: the faults a master must answer with a safe state
TIMED_INJECTIONS = ("drive_fault", "stop_tpdo", "repeat_tpdo", "stop_heartbeat")
# the tracking metrics that need nothing but pose, reference and torque (tools.tracking.metrics)
METRIC_KEYS = ("iae", "final_error_norm", "rms_error_tail", "rms_error_last10s", "max_error_last5s",
               "settling_time_s", "max_abs_torque_nm")


def _stats(values_us: np.ndarray, keys=("mean", "p50", "p99", "max", "std")) -> dict | None:
    if not len(values_us):
        return None
    every = {"mean": lambda v: float(np.mean(v)), "p50": lambda v: float(np.percentile(v, 50)),
             "p99": lambda v: float(np.percentile(v, 99)), "max": lambda v: float(np.max(v)),
             "std": lambda v: float(np.std(v))}
    return {k: every[k](values_us) for k in keys}


class PlantJudge:
    """The plant-side judge of one run. ``duration``: trajectory time judged after time zero [s]
    (None: to the end of the truth); ``nodes``: the drives (right, left), as the plant has them."""

    TOPICS = TOPICS

    def __init__(self, scenario: Scenario, duration: float | None = None, nodes: tuple[int, ...] | None = None):
        self.scenario = scenario
        self.duration = duration
        self.nodes = tuple(nodes or scenario.plant.nodes)
        self.traj = build_reference(scenario.reference)
        self.rows: list[tuple] = []                  # (τ, x, y, θ, v, ω, τ_R, τ_L) after time zero
        self.t_zero_phys: float | None = None        # physics time of time zero [s]
        self.t_zero_ns: int | None = None            # monotonic time of time zero (its SYNC's latch)
        self.truth_records = 0
        self.torque_outside = 0                      # SYNCs with a nonzero target torque to a drive not enabled
        self._was_enabled: list[bool] = []           # each drive enabled at the last truth record
        self.safe_t: list[tuple[float, bool]] = []   # (physics t, safe) per truth record after time zero
        self.injections: list[tuple[str, float, str]] = []   # the first of each timed kind: (kind, t, detail)
        self.sync_ns: list[np.ndarray] = []
        self.rpdo_ns: dict[int, list[np.ndarray]] = {n: [] for n in self.nodes}
        self._rpdo_ids = {cob_id.rpdo1(n): n for n in self.nodes}

    # ------------------------------------------------------------------ feeding
    def add(self, topic: str, records: list[dict]) -> None:
        if topic == "/plant/truth":
            self._truth(records)
        elif topic == "/plant/injection":
            seen = {k for k, _, _ in self.injections}
            for r in records:
                if r.get("kind") in TIMED_INJECTIONS and r["kind"] not in seen:
                    self.injections.append((r["kind"], float(r["t"]), str(r.get("detail", ""))))
                    seen.add(r["kind"])

    def add_frames(self, ids: np.ndarray, t_ns: np.ndarray) -> None:
        """The plant's ``/can/frames`` (its own channel: what it received and sent), as columns."""
        ids = np.asarray(ids)
        t_ns = np.asarray(t_ns, np.int64)
        self.sync_ns.append(t_ns[ids == cob_id.SYNC])
        for can_id, n in self._rpdo_ids.items():
            self.rpdo_ns[n].append(t_ns[ids == can_id])

    def add_frame_table(self, tb) -> None:
        """The same as :meth:`add_frames`, from a pyarrow table of ``/can/frames`` records (its
        ``id``, ``header.stamp`` and ``source`` columns)."""
        import pyarrow.compute as pc

        tb = tb.filter(pc.fill_null(pc.equal(tb["source"], "plant"), True))
        stamp = tb["header"].combine_chunks().field("stamp")
        t = (pc.fill_null(stamp.field("sec"), 0).to_numpy(zero_copy_only=False).astype(np.int64) * 1_000_000_000
             + pc.fill_null(stamp.field("nsec"), 0).to_numpy(zero_copy_only=False).astype(np.int64))
        self.add_frames(pc.fill_null(tb["id"].combine_chunks(), -1).to_numpy(zero_copy_only=False), t)

    def add_frame_records(self, records: list[dict]) -> None:
        recs = [r for r in records if r.get("source", "plant") == "plant"]
        ids = np.array([r.get("id", -1) for r in recs], np.int64)
        t = np.array([r["header"]["stamp"]["sec"] * 1_000_000_000 + r["header"]["stamp"]["nsec"] for r in recs],
                     np.int64)
        self.add_frames(ids, t)

    def _truth(self, records: list[dict]) -> None:
        for r in records:
            self.truth_records += 1
            states = r.get("drive_states") or []
            enabled = [s == OPERATION_ENABLED for s in states]
            if self.t_zero_phys is None:
                if states and all(enabled):
                    self.t_zero_phys, self.t_zero_ns = float(r["t"]), int(r["sample_time_ns"])
                else:
                    self._was_enabled = enabled
                    continue
            tau = r.get("tau_cmd") or [0.0, 0.0]
            targets = r.get("target_permille")
            # a nonzero target to a drive the master knew was not enabled: not enabled at this SYNC
            # and at the one before (whose TPDO told the master so before it sent this RPDO)
            if targets is not None and any(p and not e and not was for p, e, was in
                                           zip(targets, enabled, self._was_enabled)):
                self.torque_outside += 1
            self._was_enabled = enabled
            self.safe_t.append((float(r["t"]), not any(enabled) and all(x == 0 for x in tau)))
            t = float(r["t"]) - self.t_zero_phys
            if self.duration is not None and t > self.duration + 1e-9:
                continue
            self.rows.append((t, r["x"], r["y"], r["theta"], r["v"], r["omega"], *tau))

    # ------------------------------------------------------------------ the verdict
    @property
    def time_zero_reached(self) -> bool:
        return self.t_zero_phys is not None

    def metrics(self) -> dict:
        """The tracking metrics of :func:`tools.tracking.metrics.compute_metrics` that need only
        plant truth and the reference (:data:`METRIC_KEYS`), over τ ∈ [0, duration]; or
        ``{"error": why}``."""
        from tools.tracking.metrics import compute_metrics
        from tools.tracking.simulation import COLUMNS, SimulationResult

        if self.t_zero_phys is None:
            return {"error": "the drives never were all in OPERATION ENABLED: nothing to judge"}
        by_t = {}
        for row in self.rows:   # the last record at each trajectory time (a repeated SYNC time: the later)
            by_t[round(row[0] * 1e9)] = row
        rows = [by_t[k] for k in sorted(by_t)]
        if len(rows) < 2:
            return {"error": f"{len(rows)} truth record(s) after time zero: nothing to judge"}
        col = {name: i for i, name in enumerate(COLUMNS)}
        data = np.full((len(rows), len(COLUMNS)), np.nan)
        for i, (t, x, y, th, v, w, tr, tl) in enumerate(rows):
            ref = self.traj.sample(t)
            e = posture_error(ref.x, ref.y, ref.theta, x, y, th)
            for name, value in (("t", t), ("x", x), ("y", y), ("theta", th), ("v", v), ("omega", w),
                                ("x_r", ref.x), ("y_r", ref.y), ("theta_r", ref.theta), ("e1", e[0]),
                                ("e2", e[1]), ("e3", e[2]), ("tau_r", tr), ("tau_l", tl)):
                data[i, col[name]] = value
        with np.errstate(invalid="ignore"):
            full = compute_metrics(SimulationResult(self.scenario, data))
        return {k: full[k] for k in METRIC_KEYS}

    def plant_view(self) -> dict:
        """The bus and the drives as the plant saw them after time zero (µs, ms, counts)."""
        sync = np.sort(np.concatenate(self.sync_ns)) if self.sync_ns else np.zeros(0, np.int64)
        if self.t_zero_ns is not None:
            sync = sync[sync >= self.t_zero_ns]   # the SYNC of time zero: logged at its latch's time
        period = np.diff(sync) / 1e3
        after = {}
        without = np.zeros(max(len(sync) - 1, 0), bool)
        for n, blocks in self.rpdo_ns.items():
            rp = np.sort(np.concatenate(blocks)) if blocks else np.zeros(0, np.int64)
            if len(sync):
                rp = rp[rp >= sync[0]]
                k = np.searchsorted(sync, rp, "right") - 1   # the SYNC each RPDO followed
                after[str(n)] = _stats((rp - sync[k]) / 1e3, ("p50", "p99", "max"))
                got = np.zeros(len(sync), bool)
                got[k] = True
                without |= ~got[:-1]
            else:
                after[str(n)] = None
        safe = {}
        for kind, t_inj, detail in self.injections:
            t_safe = next((t for t, ok in self.safe_t if t >= t_inj and ok), None)
            safe[kind] = {"t_s": t_inj, "detail": detail,
                          "ms": None if t_safe is None else max(0.0, (t_safe - t_inj) * 1e3)}
        return {
            "time_zero_s": self.t_zero_phys,
            "truth_records": self.truth_records,
            "cycles": len(sync),
            "sync_period_us": _stats(period),
            "rpdo_after_sync_us": after,
            "cycles_without_rpdo": int(np.count_nonzero(without)),
            "torque_outside_operation_enabled": self.torque_outside,
            "time_to_safe_state_ms": safe,
        }

    def verdict(self) -> dict:
        """``{"metrics": …, **plant_view}``: the judge's whole document."""
        return {"metrics": self.metrics(), **self.plant_view()}
