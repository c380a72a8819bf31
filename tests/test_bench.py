"""exo bench: the floors compute what they are compared with, and the JSON's layout."""
import json
import subprocess
import sys

import pytest

from exo_bringup.floors import FloorUnsupported, run_numpy_floor
from exo_bringup.offline import run_offline
from exo_bringup.scenario import load_scenario
from exo_common.realtime import fifo_permitted


@pytest.mark.parametrize("scenario", ["paper_nominal", "paper_knee_disturbance"])
def test_the_numpy_floor_computes_the_engines_indices(scenario):
    # 2.5 s: the knee disturbance acts from 2 s
    ours, _ = run_numpy_floor(load_scenario(scenario), duration=2.5)
    engine = run_offline(load_scenario(scenario), "pd_adrc", duration=2.5).joints
    for joint in ("hip", "knee"):
        assert ours[joint] == pytest.approx(engine[joint], rel=1e-9)


def test_the_numpy_floor_refuses_what_it_does_not_implement():
    scenario = load_scenario("paper_nominal", {"exo_plant": {"disturbance.type": "payload"}})
    with pytest.raises(FloorUnsupported, match="step_torque"):
        run_numpy_floor(scenario, duration=0.1)


def _number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool) and value >= 0


def _spread(section):
    assert {"median", "min", "max", "values"} <= set(section)
    assert all(_number(v) for v in section["values"])


def test_quick_bench_writes_the_documented_json(tmp_path):
    out = tmp_path / "bench.json"
    result = subprocess.run([sys.executable, "-m", "exo_bringup", "bench", "--quick", "--out",
                             str(out)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    document = json.loads(out.read_text())
    default_priority = 50 if fifo_permitted(50) else 0  # exo run's default in realtime
    assert document["schema"] == "exo-bench/1" and document["quick"] is True
    assert {"cpu", "cores", "python", "rclpy", "rmw"} <= set(document["machine"])
    offline = document["offline"]
    _spread(offline["run_s"])
    _spread(offline["floor"]["run_s"])
    assert offline["samples"] == 8000 and _number(offline["ticks_per_s"])
    assert _number(offline["speedup_over_floor"])
    for variant in ("executor", "hot_path", "paced"):
        pingpong = document["pingpong"][variant]
        assert pingpong["round_trips"] > 0 and pingpong["hops_per_round_trip"] == 2
        assert pingpong["realtime_priority"] == (default_priority if variant == "paced" else 0)
        assert all(_number(pingpong["rtt_us"][key]) for key in ("p50", "p99", "max"))
    for variant in ("executor", "hot_path"):
        assert _number(document["pingpong"][variant]["round_trips_per_s"])
    paced = document["pingpong"]["paced"]
    assert paced["period_s"] == 0.001 and "round_trips_per_s" not in paced
    assert isinstance(paced["late"], int) and isinstance(paced["lost"], int)
    lockstep = document["lockstep"]
    lockstep_runs = ("no_recording", "recording") + (("sched_fifo",) if default_priority else ())
    for key in lockstep_runs:
        _spread(lockstep[key]["real_time_factor"])
    assert lockstep["no_recording"]["realtime_priority"] == 0  # lockstep's default
    assert lockstep["recording"]["realtime_priority"] == 0
    assert ("sched_fifo" in lockstep) == bool(default_priority)
    best = max(document["pingpong"][v]["round_trips_per_s"] for v in ("executor", "hot_path"))
    assert lockstep["ceiling_real_time_factor"] == pytest.approx(best / 1000.0)
    _spread(document["startup"]["startup_s"])
    realtime = document["realtime"]
    fifo = realtime["sched_fifo"]  # a second realtime run, or why SCHED_FIFO was refused
    assert fifo["realtime_priority"] == 50 and realtime["realtime_priority"] == 0
    runs = (realtime,) if "refused" in fifo else (realtime, fifo)
    assert document["startup"]["runs"] == len(lockstep_runs) + len(runs)
    for run in runs:
        assert all(_number(run["latency_ms"][key]) for key in ("p50", "p99", "max"))
        assert isinstance(run["missed_ticks"], int) and run["lost_samples"] == 0
        assert isinstance(run["meets_goal"], bool)
    for section in ("offline", "lockstep", "startup", "realtime"):
        assert isinstance(document[section]["meets_goal"], bool)
    assert "lockstep real-time factor" in result.stdout and "machine:" in result.stdout
