"""The benchmarks page lists each mutation run's survivors with the notes' reason for each, and
names a survivor the notes do not judge (benchmarks/write_page.py)."""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

import write_page  # noqa: E402

NOTES = """# notes

## Equivalent survivors, with why

### controller/

- `digital_step.DigitalControlStep.__init__` 10, 13 and `counts` 1, 5 (`count * sign` → `count /
  sign`): signs are ±1.
- `tracking_controller.start` 1, 2, 5–8: unread.

### plant_emulator/drive.py

- `_reset_application` 16: never read.
"""


def _report(target, names):
    return {"mutation": [{"target": target, "survivors": names}]}


def test_survivors_are_listed_with_their_reasons_and_the_unjudged_named(tmp_path):
    notes = tmp_path / "notes.md"
    notes.write_text(NOTES, encoding="utf-8")
    names = ["controller.digital_step.xǁDigitalControlStepǁ__init____mutmut_13",
             "controller.digital_step.xǁDigitalControlStepǁcounts__mutmut_5",
             "controller.tracking_controller.xǁTrackingControllerǁstart__mutmut_7",
             "controller.tracking_controller.xǁTrackingControllerǁstart__mutmut_9",
             "controller.posture.x_wrap_angle__mutmut_6"]
    text = write_page.survivors_text(_report("controller/*", names), notes)
    assert "Survivors of `controller/*` in this run (5):" in text
    assert "`tracking_controller.TrackingController.start` 7, 9" in text
    assert "- `tracking_controller.start` 1, 2, 5–8: unread." in text
    assert "- `_reset_application` 16: never read." not in text   # another module's reasons
    assert text.endswith("Not judged in the notes: `tracking_controller.TrackingController.start` 9, "
                         "`posture.wrap_angle` 6.")   # in the report's order


def test_a_single_file_target_takes_bare_function_names(tmp_path):
    notes = tmp_path / "notes.md"
    notes.write_text(NOTES, encoding="utf-8")
    text = write_page.survivors_text(_report("plant_emulator/drive.py", [
        "plant_emulator.drive.xǁEmulatedDriveǁ_reset_application__mutmut_16"]), notes)
    assert text.endswith("Not judged in the notes: none.")


def test_no_survivors_no_text(tmp_path):
    assert write_page.survivors_text(_report("bus/cia402.py", []), tmp_path / "none.md") == ""
