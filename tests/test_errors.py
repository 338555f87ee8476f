"""One exception tree: every exception class the project defines derives from ``WmrHilError``."""

import importlib
import inspect
import pkgutil

import pytest

from wmr_hil_errors import WmrHilError

PACKAGES = ("controller", "bus", "plant_emulator", "firmware_sim", "runlog", "tools")


def _project_exceptions() -> dict[str, type]:
    found = {}
    for package in PACKAGES:
        root = importlib.import_module(package)
        for info in pkgutil.walk_packages(root.__path__, f"{package}."):
            module = importlib.import_module(info.name)
            for name, obj in vars(module).items():
                if inspect.isclass(obj) and issubclass(obj, BaseException) and obj.__module__ == info.name:
                    found[f"{info.name}.{name}"] = obj
    return found


EXCEPTIONS = _project_exceptions()


def test_the_walk_finds_the_known_errors():
    # a walk that found nothing would pass the test below vacuously
    assert {"bus.transport.TransportError", "firmware_sim.bring_up.BringUpError",
            "tools.scenario.ScenarioError"} <= set(EXCEPTIONS)


@pytest.mark.parametrize("name", sorted(n for n, c in EXCEPTIONS.items() if issubclass(c, Exception)))
def test_every_project_error_derives_from_the_base(name):
    assert issubclass(EXCEPTIONS[name], WmrHilError)


def test_only_control_flow_signals_stand_outside_exception():
    # a BaseException that is not an Exception is a signal (like KeyboardInterrupt), not an error:
    # ``except Exception`` must not swallow it
    assert sorted(n for n, c in EXCEPTIONS.items() if not issubclass(c, Exception)) == [
        "tools.bench.lifetime.StopNow", "tools.bench.lifetime.StopSignal"]
    from tools.bench.lifetime import StopSignal

    assert issubclass(StopSignal, KeyboardInterrupt)   # every Ctrl-C cleanup cleans up for SIGTERM too


def test_one_except_catches_a_project_error():
    from bus.transport import TransportError

    with pytest.raises(WmrHilError):
        raise TransportError("no such transport")
