"""The MAVLink parameter table: controller and firmware tunables, applied between cycles.

Controller parameters replace a field of the controller configuration (checked as a whole, so
k_min ≤ k_max holds) and hand the new configuration to the live controller through its public
``TrackingController.retune``; firmware parameters replace a field of the firmware configuration.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

from controller.config import ControllerConfig
from controller.tracking_controller import TrackingController
from firmware_sim.config import FirmwareConfig
from firmware_sim.mavlink_link import Param


class ParameterBridge:
    """Reads and writes the configurations through ``get_*``/``set_*`` callables of the owner."""

    def __init__(self, get_controller_cfg: Callable[[], ControllerConfig],
                 set_controller_cfg: Callable[[ControllerConfig], None],
                 live_controller: Callable[[], TrackingController | None],
                 get_firmware_cfg: Callable[[], FirmwareConfig],
                 set_firmware_cfg: Callable[[FirmwareConfig], None]) -> None:
        self._ctl_get, self._ctl_set, self._live = get_controller_cfg, set_controller_cfg, live_controller
        self._fw_get, self._fw_set = get_firmware_cfg, set_firmware_cfg

    def _ctl(self, name: str, fieldname: str, lo: float, hi: float, index: int | None = None,
             locked: bool = False) -> Param:
        def get():
            value = getattr(self._ctl_get(), fieldname)
            return value if index is None else value[index]

        def set_(v):
            cur = getattr(self._ctl_get(), fieldname)
            new = v if index is None else tuple(v if i == index else c for i, c in enumerate(cur))
            cfg = replace(self._ctl_get(), **{fieldname: new})
            try:
                cfg.check()  # cross-field rules (k_min <= k_max): a ValueError refuses the set
            except ValueError:
                raise ValueError("k_min would exceed k_max") from None
            self._ctl_set(cfg)
            live = self._live()
            if live is not None:
                live.retune(cfg)
        return Param(name, get, set_, lo, hi, locked_while_running=locked)

    def _fw(self, name: str, fieldname: str, lo: float, hi: float, integer: bool = False) -> Param:
        def set_(v):
            self._fw_set(replace(self._fw_get(), **{fieldname: v}))
        return Param(name, lambda: getattr(self._fw_get(), fieldname), set_, lo, hi, integer=integer)

    def params(self) -> list[Param]:
        ctl, fw = self._ctl, self._fw
        params = [ctl("CTL_K4", "k4", 0, 1e4), ctl("CTL_K5", "k5", 0, 1e4), ctl("CTL_A", "activation_a", 1e-6, 1e3),
                  ctl("CTL_EPS", "boundary_layer", 1e-9, 1e3)]
        params += [ctl(f"CTL_LAMBDA{i + 1}", "learning_rates", 0, 1e4, i) for i in range(3)]
        params += [ctl(f"CTL_KMIN{i + 1}", "k_min", 1e-6, 1e4, i) for i in range(3)]
        params += [ctl(f"CTL_KMAX{i + 1}", "k_max", 1e-6, 1e6, i) for i in range(3)]
        params += [ctl(f"CTL_KINIT{i + 1}", "k_initial", 0, 1e4, i, locked=True) for i in range(3)]
        params += [ctl(f"CTL_L{i + 1}", "observer_gain", 1e-6, 1e6, i, locked=True) for i in range(2)]
        params += [ctl("CTL_EST_BW", "estimator_bandwidth_hz", 0.1, 1e4, locked=True)]
        params += [fw("FW_MISS_LIMIT", "missing_tpdo_limit", 0, 1000, True),
                   fw("FW_LOSS_MS", "tpdo_loss_ms", 0.1, 60000.0),
                   fw("FW_HB_TMO_MS", "drive_heartbeat_timeout_ms", 1, 65535, True),
                   fw("FW_FAULT_HOLD", "fault_hold_cycles", 1, 100000, True),
                   fw("FW_TPDO_BUDGET", "tpdo_budget", 0.05, 0.95)]
        return params
