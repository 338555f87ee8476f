"""Scenario files (TOML): loading, validation with field-naming errors, and overrides.

Every configuration dataclass of the project declares its fields with ``setting(...)``
(metadata ``doc``, ``lo``, ``hi``, ``choices``, ``length``); ``build`` checks a TOML table
against such a class. A bad file is refused as a whole with ``ScenarioError`` naming the field.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from controller.config import ControllerConfig
from controller.model import RobotModel
from controller.reference_config import ReferenceConfig
from controller.settings import setting
from firmware_sim.config import FirmwareConfig
from plant_emulator.config import InjectionConfig, PlantConfig
from plant_emulator.disturbances import DisturbanceConfig
from plant_emulator.drivetrain import MotorParameters
from plant_emulator.robot import InitialState, RobotParameters
from wmr_hil_errors import WmrHilError

MODES = ("continuous", "digital")


class ScenarioError(WmrHilError, ValueError):
    """A scenario that cannot be run; the message names the field and the allowed values."""


@dataclass(frozen=True)
class SimulationConfig:
    """How the in-process closed loop is run (``wmr-hil simulate``)."""

    mode: str = setting("digital", "continuous: controller at the integrator rate on the exact "
                        "state; digital: sampled controller on encoder counts with ZOH", choices=MODES)
    duration: float = setting(20.0, "simulated time [s]", 1e-3, 1e5)
    integrator_step: float = setting(2.5e-4, "largest RK4 step of the plant [s]", 1e-7, 0.1)
    sample_rate: float = setting(1000.0, "digital: controller sample rate [Hz]", 1.0, 1e5)
    actuation_delay: float = setting(0.0, "digital: delay from sample to torque application [s]",
                                     0.0, 1.0)
    counts_per_rev: int = setting(4096, "digital: encoder increments per wheel revolution", 1, 2**24)
    torque_quantum: float = setting(0.001, "digital: torque set-point resolution [N·m] "
                                    "(1 per mille of a 1 N·m rated torque)", 0.0, 100.0)
    torque_limit: float = setting(10.0, "digital: torque saturation |τ| [N·m] (0x6072)", 1e-6, 1e4)
    record_every: int = setting(1, "keep every n-th sample in the time series", 1, 10**6)


@dataclass(frozen=True)
class DutConfig:
    """``[dut]``: the device under test, a master of the user's in place of the built-in firmware
    (``wmr-hil bench --dut``; docs/dut.md). ``command``: the program and its arguments (a list, or one
    string split as a shell splits words) with placeholders ``{interface}`` ``{channel}`` ``{port}``
    ``{rate}`` ``{duration}`` ``{eds}`` ``{nodes}`` ``{out}`` ``{reference}`` (and the same in
    ``WMR_HIL_*`` variables); ``env``: more environment variables; ``cwd``: its working folder."""

    command: tuple[str, ...] = ()
    env: tuple[tuple[str, str], ...] = ()
    cwd: str = ""
    ready_timeout_s: float = setting(30.0, "time from the DUT's start to every drive in OPERATION ENABLED [s]",
                                     0.1, 3600.0)
    stop_grace_s: float = setting(5.0, "time between SIGTERM and SIGKILL to the DUT's process group [s]",
                                  0.0, 600.0)


def dut_from_table(table: Any, prefix: str = "dut", need_command: bool = True) -> DutConfig:
    """``[dut]`` checked: ``command`` a non-empty list of strings or a string, ``env`` a table of strings.
    ``need_command=False``: a table without ``command`` holds only the DUT's settings (its command comes
    from ``bench --dut`` or a campaign's ``dut``) and gives an empty ``command``."""
    import shlex

    if not isinstance(table, dict):
        raise ScenarioError(f"{prefix} must be a table")
    table = dict(table)
    command = table.pop("command", None)
    if command is None and not need_command:
        command = []   # the settings alone
    else:
        if isinstance(command, str):
            try:
                command = shlex.split(command)
            except ValueError as exc:
                raise ScenarioError(f"{prefix}.command = {command!r}: {exc}") from None
        if not isinstance(command, list) or not command or not all(isinstance(a, str) for a in command):
            raise ScenarioError(f"{prefix}.command = {command!r} must be a non-empty list of strings or a string")
    env = table.pop("env", {})
    if not isinstance(env, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in env.items()):
        raise ScenarioError(f"{prefix}.env = {env!r} must be a table of strings (NAME = \"value\")")
    cwd = table.pop("cwd", "")
    if not isinstance(cwd, str):
        raise ScenarioError(f"{prefix}.cwd = {cwd!r} must be a string")
    rest = build(DutConfig, table, prefix)
    return replace(rest, command=tuple(command), env=tuple(sorted(env.items())), cwd=cwd)


@dataclass(frozen=True)
class Scenario:
    """A complete run description; each part is validated on load."""

    name: str = "paper"
    description: str = ""
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    robot: RobotParameters = field(default_factory=RobotParameters)
    initial: InitialState = field(default_factory=InitialState)
    disturbance: tuple[DisturbanceConfig, ...] = (DisturbanceConfig(),)
    model: RobotModel = field(default_factory=RobotModel)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    plant: PlantConfig = field(default_factory=PlantConfig)
    motor: MotorParameters = field(default_factory=MotorParameters)
    injection: InjectionConfig = field(default_factory=InjectionConfig)
    firmware: FirmwareConfig = field(default_factory=FirmwareConfig)
    dut: DutConfig | None = None


SECTIONS: dict[str, type] = {
    "reference": ReferenceConfig, "robot": RobotParameters, "initial": InitialState,
    "model": RobotModel, "controller": ControllerConfig, "simulation": SimulationConfig,
    "plant": PlantConfig, "motor": MotorParameters, "injection": InjectionConfig, "firmware": FirmwareConfig,
}


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _check_number(name: str, value: Any, meta: dict, integer: bool) -> float | int:
    if not _is_number(value) or (integer and not isinstance(value, int)):
        raise ScenarioError(f"{name} = {value!r} must be {'an integer' if integer else 'a number'}")
    if not math.isfinite(value):
        raise ScenarioError(f"{name} = {value!r} must be finite")
    lo, hi = meta.get("lo"), meta.get("hi")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ScenarioError(f"{name} = {value!r} is outside the allowed range [{lo}, {hi}]")
    return value


def _check_value(name: str, value: Any, type_name: str, meta: dict) -> Any:
    if type_name == "bool":
        if not isinstance(value, bool):
            raise ScenarioError(f"{name} = {value!r} must be true or false")
        return value
    if type_name == "str":
        choices = meta.get("choices")
        if not isinstance(value, str) or (choices and value not in choices):
            raise ScenarioError(f"{name} = {value!r} must be one of {', '.join(choices or ())}")
        return value
    if type_name in ("float", "int"):
        return _check_number(name, value, meta, type_name == "int")
    length = meta.get("length")
    if length is not None:
        if not isinstance(value, (list, tuple)) or len(value) != length:
            raise ScenarioError(f"{name} = {value!r} must be a list of {length} numbers")
        return tuple(_check_number(f"{name}[{i}]", v, meta, False) for i, v in enumerate(value))
    if not isinstance(value, (list, tuple)):
        raise ScenarioError(f"{name} = {value!r} must be a list")
    return tuple(tuple(v) if isinstance(v, list) else v for v in value)


def build(cls: type, table: Any, prefix: str) -> Any:
    """An instance of the dataclass ``cls`` from a TOML table, every field checked."""
    if not isinstance(table, dict):
        raise ScenarioError(f"{prefix} must be a table")
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(table) - set(known))
    if unknown:
        raise ScenarioError(f"{prefix}.{unknown[0]} is not a known setting; known: {', '.join(known)}")
    values = {}
    for name, value in table.items():
        f = known[name]
        values[name] = _check_value(f"{prefix}.{name}", value, str(f.type), dict(f.metadata))
    try:
        obj = cls(**values)
        check = getattr(obj, "check", None)
        if check is not None:
            check()
    except ScenarioError:
        raise
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"{prefix}: {exc}") from None
    return obj


def _check_disturbance(d: DisturbanceConfig, name: str) -> None:
    for i, term in enumerate(d.terms):
        if (not isinstance(term, (list, tuple)) or len(term) != 4 or term[0] not in (0, 1)
                or not all(_is_number(v) and math.isfinite(v) for v in term)):
            raise ScenarioError(f"{name}.terms[{i}] = {term!r} must be [channel 0|1, amplitude, "
                                "frequency Hz, phase rad]")


def _check_reference(r: ReferenceConfig) -> None:
    if r.kind == "waypoints":
        pts = r.waypoints
        if len(pts) < 3 or not all(isinstance(p, (list, tuple)) and len(p) == 2
                                   and all(_is_number(c) for c in p) for p in pts):
            raise ScenarioError("reference.waypoints must be a list of at least 3 [X, Y] pairs")


def scenario_from_dict(data: dict[str, Any]) -> Scenario:
    """Validate a parsed TOML document into a ``Scenario``."""
    allowed = set(SECTIONS) | {"scenario", "disturbance", "dut"}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ScenarioError(f"[{unknown[0]}] is not a known section; known: {', '.join(sorted(allowed))}")
    meta = data.get("scenario", {})
    if not isinstance(meta, dict) or set(meta) - {"name", "description"}:
        raise ScenarioError("[scenario] may hold only name and description")
    sections = {key: build(cls, data.get(key, {}), key) for key, cls in SECTIONS.items()}
    raw = data.get("disturbance", [{"kind": "paper"}])
    if isinstance(raw, dict):
        raw = [raw]
    if not isinstance(raw, list):
        raise ScenarioError("disturbance must be a table or an array of tables")
    dist = tuple(build(DisturbanceConfig, d, f"disturbance[{i}]") for i, d in enumerate(raw))
    for i, d in enumerate(dist):
        _check_disturbance(d, f"disturbance[{i}]")
    _check_reference(sections["reference"])
    # a [dut] without a command is the settings of a DUT named elsewhere (bench --dut, a campaign's dut),
    # so that `--dut CMD --set dut.ready_timeout_s=…` works; the processes a bench starts get the same
    dut = dut_from_table(data["dut"], need_command=False) if "dut" in data else None
    return Scenario(name=str(meta.get("name", "paper")), description=str(meta.get("description", "")),
                    disturbance=dist, dut=dut, **sections)


def read_toml(path: str | Path, error: type[Exception], what: str = "") -> dict[str, Any]:
    """The TOML document at ``path``; a file that cannot be read or is not TOML raises ``error``
    with a one-line message (``what``: the kind of file it names, e.g. "scenario")."""
    p = Path(path)
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise error(f"cannot read {what + ' ' if what else ''}{p}: {exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise error(f"{p} is not valid TOML: {exc}") from None


def load_scenario(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    """Read, override (``section.key=value`` in TOML syntax) and validate a scenario file."""
    data = read_toml(path, ScenarioError, "scenario")
    for item in overrides:
        apply_override(data, item)
    return scenario_from_dict(data)


def apply_override(data: dict[str, Any], item: str) -> None:
    """Set ``section.key=value`` (value in TOML syntax, e.g. ``controller.adaptive=false``)."""
    key, sep, raw = item.partition("=")
    section, dot, name = key.strip().partition(".")
    if not sep or not dot or not name:
        raise ScenarioError(f"override {item!r} must look like section.key=value")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # a bare word such as tanh is taken as a string
    target = data.setdefault(section, {})
    if not isinstance(target, dict):
        raise ScenarioError(f"override {item!r}: [{section}] is not a single table")
    target[name] = value


def scenario_or_default(path: str | None, overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    """The scenario file at ``path`` with ``overrides``, or the embedded default (the paper's) with them."""
    if path:
        return load_scenario(path, overrides)
    data: dict[str, Any] = {}
    for item in overrides:
        apply_override(data, item)
    return scenario_from_dict(data)


def add_scenario_args(p, mode: bool = True) -> None:
    """--scenario and --set (and --mode), as every command that runs a scenario takes them."""
    p.add_argument("--scenario", help="scenario TOML file (default: the paper's)")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="override a setting")
    if mode:
        p.add_argument("--mode", choices=("realtime", "lockstep"))
