"""Configuration of the plant process: drives, encoders, injection of bus and drive faults."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from plant_emulator.settings import setting

MODES = ("realtime", "lockstep")
JITTER = ("uniform", "exponential", "normal")


@dataclass(frozen=True)
class PlantConfig:
    """How the plant process runs."""

    mode: str = setting("lockstep", "lockstep: one control period of physics per SYNC, no wall clock; "
                        "realtime: physics follows the wall clock, encoders latched at SYNC arrival",
                        choices=MODES)
    nodes: tuple[int, int] = setting((1, 2), "CANopen node ids of the (right, left) wheel drives", 1, 127,
                                     length=2)
    counts_per_rev: int = setting(4096, "encoder increments per motor revolution (0x608F default)", 1, 2**24)
    eds: str = setting("", "EDS of the drives the plant emulates ('': bus/wmr_drive.eds): their object "
                       "dictionary, PDOs and optional objects; its 0x608F and 0x6091 are then the encoder and "
                       "the gearbox (in place of counts_per_rev and motor.gear_ratio); the firmware brings "
                       "it up too unless firmware.eds names another")
    encoder_noise_counts: float = setting(0.0, "std. dev. of integer count noise added at each latch",
                                          0.0, 1e4)
    seed: int = setting(1, "seed of encoder noise and of every random injection", 0, 2**32 - 1)
    truth_every: int = setting(1, "log ground truth every n-th SYNC", 1, 10**6)
    rt_priority: int = setting(-1, "realtime: SCHED_FIFO priority of the plant (-1: one step below the "
                               "firmware's, so that on a shared CPU the master's deadline comes first and "
                               "the drives answer while the master waits for them; 0: do not ask)", -1, 99)
    cpu: int = setting(-2, "realtime: CPU to pin the plant to (-2: a CPU apart from the firmware's where there "
                       "are two or more and SCHED_FIFO was granted; -1: do not pin)", -2, 1023)
    lock_memory: bool = setting(True, "realtime: mlockall(MCL_CURRENT | MCL_FUTURE)")
    spin_us: float = setting(150.0, "realtime: poll the bus without sleeping from this long before the next "
                             "SYNC is due until it arrived (0: block in recv only)", 0.0, 1e5)
    hold_until_enabled: bool = setting(True, "holding brake engaged until both drives are in OPERATION "
                                       "ENABLED (physics time 0 = that SYNC); false: from the first "
                                       "SYNC in NMT operational")

    def check(self) -> None:
        if self.eds and not Path(self.eds).is_file():
            raise ValueError(f"plant.eds = {self.eds!r}: no such file")


@dataclass(frozen=True)
class InjectionConfig:
    """What real buses and drives do, injected by the plant; each acts only after the first SYNC
    in operational (bring-up over SDO is left alone) and is logged when it acts.

    rx = frames the plant receives (SYNC, RPDO, heartbeat from the master); tx = frames it sends.
    Each is carried out by ``plant_emulator/injection.py``.
    """

    latency_rx_us: float = setting(0.0, "fixed delay added to every received frame [µs]", 0.0, 1e6)
    latency_tx_us: float = setting(0.0, "fixed delay added to every sent frame [µs]", 0.0, 1e6)
    jitter_rx_us: float = setting(0.0, "jitter scale on received frames [µs]", 0.0, 1e6)
    jitter_tx_us: float = setting(0.0, "jitter scale on sent frames [µs]", 0.0, 1e6)
    jitter: str = setting("uniform", "jitter distribution: uniform [0, scale], exponential (mean = scale), "
                          "normal (|N(0, scale)|)", choices=JITTER)
    drop_rx: float = setting(0.0, "probability that a received frame is lost", 0.0, 1.0)
    drop_tx: float = setting(0.0, "probability that a sent frame is lost", 0.0, 1.0)
    duplicate_tx: float = setting(0.0, "probability that a sent frame goes out twice", 0.0, 1.0)
    reorder_tx: float = setting(0.0, "probability that a sent frame is held back behind the next one",
                                0.0, 1.0)
    corrupt_tx: float = setting(0.0, "probability that a sent frame has one payload byte flipped", 0.0, 1.0)
    corrupt_rx: float = setting(0.0, "probability that a received frame has one payload byte flipped",
                                0.0, 1.0)
    stop_heartbeat_node: int = setting(0, "node id whose heartbeat stops (0: none), from stop_heartbeat_time_s",
                                       0, 127)
    stop_heartbeat_time_s: float = setting(0.0, "plant time the heartbeat of stop_heartbeat_node stops [s]",
                                           0.0, 1e6)
    repeat_tpdo_node: int = setting(0, "node id that keeps repeating its last TPDO (stale latch) (0: none)",
                                    0, 127)
    repeat_tpdo_time_s: float = setting(0.0, "plant time from which repeat_tpdo_node repeats [s]", 0.0, 1e6)
    babble_id: int = setting(0, "CAN id a babbling node floods (0: none)", 0, 0x7FF)
    babble_rate_hz: float = setting(0.0, "frames per second of the babbling node", 0.0, 1e5)
    babble_start_s: float = setting(0.0, "plant time the babbling starts [s]", 0.0, 1e6)
    babble_duration_s: float = setting(1e9, "how long it babbles [s]", 0.0, 1e9)
    drive_fault_node: int = setting(0, "node id of a drive that faults (0: none)", 0, 127)
    drive_fault_time_s: float = setting(0.0, "plant time of that drive fault [s]", 0.0, 1e6)
    wire_bitrate: float = setting(0.0, "emulate a physical bus at this bit rate [bit/s] (0: off): frames "
                                  "serialised, delayed by their bits (worst-case stuffing off), "
                                  "arbitration by id", 0.0, 1e7)
    stop_tpdo_node: int = setting(0, "node id whose TPDOs stop (0: none), from stop_tpdo_time_s", 0, 127)
    stop_tpdo_time_s: float = setting(0.0, "plant time the TPDOs of stop_tpdo_node stop [s]", 0.0, 1e6)
    stop_tpdo_duration_s: float = setting(1e9, "how long they stay stopped before they resume [s]", 0.0, 1e9)

    @property
    def any_frame_effect(self) -> bool:
        return any((self.latency_rx_us, self.latency_tx_us, self.jitter_rx_us, self.jitter_tx_us,
                    self.drop_rx, self.drop_tx, self.duplicate_tx, self.reorder_tx, self.corrupt_tx,
                    self.corrupt_rx, self.wire_bitrate))
