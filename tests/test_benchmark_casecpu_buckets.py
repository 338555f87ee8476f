"""The casecpu benchmark's profile buckets and least cost (benchmarks/casecpu_benchmarks.py): a sampled stack counts
to the bucket of its innermost frame in the project's code, whatever library it called into."""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

import casecpu_benchmarks as cb  # noqa: E402

LOOP = "Firmware._loop (firmware_sim/firmware.py:620)"


def test_a_library_call_counts_to_the_project_frame_that_made_it():
    stack = [LOOP, "Firmware._collect (firmware_sim/firmware.py:290)", "RunLog.drain (runlog/writer.py:185)",
             "dumps (orjson/__init__.py:1)"]
    assert cb._bucket(stack) == "logging"
    stack = [LOOP, "Firmware._collect (firmware_sim/firmware.py:300)",
             "UdpMulticastBus._take (bus/udp_multicast.py:125)"]
    assert cb._bucket(stack) == "transport"


def test_the_cycles_own_code_and_the_rest_of_bus_have_their_buckets():
    assert cb._bucket([LOOP, "Firmware._update (firmware_sim/firmware.py:420)"]) == "cycle"
    assert cb._bucket([LOOP, "FrameCodec.decode (bus/codecs.py:240)"]) == "codecs"
    assert cb._bucket([LOOP, "DigitalControlStep.control (controller/digital_step.py:80)",
                       "TrackingController.compute (controller/tracking_controller.py:93)"]) == "controller"
    assert cb._bucket(["PlantProcess.run (plant_emulator/process.py:490)",
                       "RobotPlant.advance (plant_emulator/robot.py:110)", "<built-in> (math:0)"]) == "physics"


def test_the_least_cost_is_the_simulation_plus_the_floor_and_levels_are_counted_above_it():
    floor = {"project": {"cpu_ms_per_simulated_s_at_500_hz": 60.0}, "raw": {"cpu_ms_per_simulated_s_at_500_hz": 30.0}}
    got = cb.least_cost(20.0, floor, {"full": 240.0, "minimal": 190.0})
    assert got["project"] == {"least_ms_per_simulated_s": 80.0, "least_ratio_to_simulate": 4.0,
                              "above_least_ms_per_simulated_s": {"full": 160.0, "minimal": 110.0}}
    assert got["raw"]["least_ratio_to_simulate"] == 2.5
    assert got["raw"]["above_least_ms_per_simulated_s"]["full"] == 190.0


def test_the_real_time_factor_bound_is_one_ms_over_the_simulated_cycle_plus_the_floor():
    floor = {"project": {"cpu_us_per_cycle": 125.0}, "raw": {"cpu_us_per_cycle": 60.0}}
    got = cb.rtf_bound(40.0, floor)   # 40 ms CPU per simulated s at 1 kHz: 40 µs a cycle
    assert got["project"] == {"least_cycle_us": 165.0, "real_time_factor_at_most": round(1000 / 165, 2)}
    assert got["raw"]["real_time_factor_at_most"] == 10.0
