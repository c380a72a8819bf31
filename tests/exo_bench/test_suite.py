"""exo bench: the floors compute what they are compared with, and the JSON's layout."""
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from exo_bench import suite as bench
from exo_bench.batch import SCENARIOS as BATCH_SCENARIOS
from exo_bench.numpy_floor import FloorUnsupported, run_numpy_floor
from exo_bringup.orchestrator import GraphError
from exo_bringup.request import DEFAULT_RT_PRIORITY
from exo_common.realtime import fifo_permitted
from exo_sim.offline import run_offline
from exo_sim.scenario import load_scenario


@pytest.mark.parametrize("scenario", ["paper_match_nominal", "paper_match_knee_disturbance"])
def test_the_numpy_floor_computes_the_engines_indices(scenario):
    # 2.5 s: the knee disturbance acts from 2 s
    ours, _ = run_numpy_floor(load_scenario(scenario), duration=2.5)
    engine = run_offline(load_scenario(scenario), "pd_adrc", duration=2.5).joints
    for joint in ("hip", "knee"):
        assert ours[joint] == pytest.approx(engine[joint], rel=1e-9)


def test_the_numpy_floor_refuses_what_it_does_not_implement():
    scenario = load_scenario("paper_match_nominal",
                             {"exo_plant": {"disturbance.type": "payload"}})
    with pytest.raises(FloorUnsupported, match="step_torque"):
        run_numpy_floor(scenario, duration=0.1)


def _number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool) and value >= 0


def _spread(section):
    assert {"median", "min", "max", "values"} <= set(section)
    assert all(_number(v) for v in section["values"])


@pytest.mark.ros
@pytest.mark.slow
def test_quick_bench_writes_the_documented_json(tmp_path):
    out = tmp_path / "bench.json"
    result = subprocess.run([sys.executable, "-m", "exo_cli", "bench", "--quick", "--out",
                             str(out)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    document = json.loads(out.read_text())
    fifo = fifo_permitted(DEFAULT_RT_PRIORITY)  # exo run's default in realtime where permitted
    assert document["schema"] == "exo-bench/3" and document["quick"] is True
    assert document["sched_fifo_permitted"] is fifo
    assert {"cpu", "cores", "python", "rclpy", "rmw"} <= set(document["machine"])
    offline = document["offline"]
    _spread(offline["run_s"])
    _spread(offline["floor"]["run_s"])
    assert offline["samples"] == 8000 and _number(offline["ticks_per_s"])
    assert _number(offline["speedup_over_floor"])
    assert [row["scenario"] for row in document["batch"]] == list(BATCH_SCENARIOS)
    for row in document["batch"]:
        assert row["legs"] == 1000 and row["duration_s"] == 8.0
        assert row["runs_per_s"] == pytest.approx(1000 / row["run_s"])
        assert row["speedup"] == pytest.approx(row["runs_per_s"] / row["offline_runs_per_s"])
        assert row["meets_goal"] is (row["speedup"] >= row["goal_speedup"])
    pingpong = document["pingpong"]
    fifo_pingpongs = {"hot_path_sched_fifo", "paced_sched_fifo"}
    assert set(pingpong) == {"executor", "hot_path", "paced"} | (fifo_pingpongs if fifo else set())
    for key, figures in pingpong.items():
        assert figures["round_trips"] > 0 and _number(figures["connect_s"])
        assert figures["realtime_priority"] == (DEFAULT_RT_PRIORITY if key in fifo_pingpongs else 0)
        assert all(_number(figures["rtt_us"][k]) for k in ("p50", "p99", "max"))
        paced = key.startswith("paced")
        assert ("round_trips_per_s" in figures) is not paced
        if paced:
            assert isinstance(figures["late"], int) and isinstance(figures["lost"], int)
            assert 0 <= figures["late_by_schedule"] <= figures["pings"]
        else:
            assert _number(figures["round_trips_per_s"])
    lockstep = document["lockstep"]
    lockstep_runs = ("no_recording", "recording") + (("sched_fifo",) if fifo else ())
    assert ("sched_fifo" in lockstep) is fifo
    for key in lockstep_runs:
        run = lockstep[key]
        _spread(run["real_time_factor"])
        assert run["realtime_priority"] == (DEFAULT_RT_PRIORITY if key == "sched_fifo" else 0)
        # a recorded run counts what was not published and what the bag lacks
        assert ("bag_lost_samples" in run) is (key == "recording")
        assert run.get("bag_lost_samples", 0) >= 0 and run.get("not_published_samples", 0) >= 0
        # each ceiling from the free-running ping-pong under the run's own scheduling
        ceiling = pingpong[run["ceiling_from"].removeprefix("pingpong.")]
        assert "round_trips_per_s" in ceiling
        assert ceiling["realtime_priority"] == run["realtime_priority"]
        assert _number(run["ceiling_real_time_factor"]) and _number(run["fraction_of_ceiling"])
    startup = document["startup"]
    _spread(startup["startup_s"])
    _spread(startup["floor_s"])
    assert _number(startup["over_floor"])
    realtime = document["realtime"]
    assert ("sched_fifo" in realtime) is fifo
    runs = (realtime, realtime["sched_fifo"]) if fifo else (realtime,)
    assert startup["runs"] == len(lockstep_runs) + len(runs)
    for run, priority in zip(runs, (0, DEFAULT_RT_PRIORITY), strict=False):
        assert run["realtime_priority"] == priority and run["recording"] is True
        # each latency against the paced ping-pong under the run's own scheduling
        floor = pingpong[run["latency_floor_from"].removeprefix("pingpong.")]
        assert "period_s" in floor and floor["realtime_priority"] == priority
        assert all(_number(run["latency_ms"][key]) for key in ("p50", "p99", "max"))
        assert _number(run["latency_p99_over_floor_p99"]) and _number(run["tick_gap_ms"]["p99"])
        for key in ("catch_up_ticks", "late_ticks", "stale_command_ticks",
                    "commands_missed_tick", "metrics_lost_samples", "bag_lost_samples",
                    "not_published_samples"):
            assert isinstance(run[key], int) and run[key] >= 0, key
        assert set(run["bag_samples"]) == {"/joint_states", "/joint_command", "/exo/eso"}
        assert run["expected_samples"] > 0
        assert isinstance(run["meets_goal"], bool) and isinstance(run["meets_floor_goals"], bool)
    for section in ("offline", "lockstep", "startup", "realtime"):
        assert isinstance(document[section]["meets_goal"], bool)
    assert "events_executor" not in pingpong  # only when asked for
    assert "lockstep real-time factor" in result.stdout and "machine:" in result.stdout


def test_a_sample_not_published_is_told_from_one_published_and_not_recorded():
    document = {"published_samples": {"/joint_states": 3000, "/joint_command": 2990,
                                      "/exo/eso": 2990},
                "bag_samples": {"/joint_states": 2998, "/joint_command": 2990,
                                "/exo/eso": 2985}}
    accounting = bench.sample_accounting(document, 3000)
    assert accounting["/joint_states"] == {"expected": 3000, "published": 3000,
                                           "recorded": 2998, "not_published": 0,
                                           "not_recorded": 2}
    assert (accounting["/joint_command"]["not_published"],
            accounting["/joint_command"]["not_recorded"]) == (10, 0)
    assert (accounting["/exo/eso"]["not_published"],
            accounting["/exo/eso"]["not_recorded"]) == (10, 5)


@pytest.mark.parametrize("p99_ratio, stale_share, meets", [
    (1.5, 0.02, True),      # both at their limits: 1.5x the p99, 2x the floor's 1 %
    (1.51, 0.01, False),
    (1.0, 0.0201, False),
    (None, 0.0, False),     # no latency measured: not met
])
def test_the_floor_goals_are_multiples_of_the_same_runs_ping_pong(p99_ratio, stale_share,
                                                                  meets):
    run = {"latency_p99_over_floor_p99": p99_ratio, "goal_latency_p99_over_floor": 1.5,
           "stale_command_share": stale_share, "stale_floor_share": 0.01,
           "goal_stale_over_floor": 2.0}
    assert bench.meets_floor_goals(run) is meets


def test_a_failed_sched_fifo_run_fails_the_bench_instead_of_counting_as_refused(
        tmp_path, monkeypatch):
    figures = {"round_trips_per_s": 4000.0, "connect_s": 0.3,
               "rtt_us": {"p50": 200.0, "p99": 400.0, "max": 900.0}}
    pingpong = dict.fromkeys(("hot_path", "hot_path_sched_fifo", "paced", "paced_sched_fifo"),
                             dict(figures, pings=2000, late_by_schedule=4))

    def run_graph(request):
        if request.mode == "realtime" and request.realtime_priority:
            raise GraphError("run stalled at t = 1.000 s: no progress for 30 s")
        latency = {"p50": 0.2, "p99": 0.5, "max": 1.0}
        timing = {"real_time_factor": 2.0, "startup_s": 1.0,
                  "realtime_priority": request.realtime_priority, "achieved_rate_hz": 1000.0,
                  "tick_gap_ms": latency, "tick_lateness_ms": latency, "catch_up_ticks": 0,
                  "late_ticks": 0, "latency_ms": latency, "stale_command_ticks": 0,
                  "commands_missed_tick": 0}
        return {"timing": timing, "lost_samples": 0, "samples": 3000,
                "published_samples": dict.fromkeys(bench.PER_SAMPLE_TOPICS, 3000),
                "bag_samples": dict.fromkeys(bench.PER_SAMPLE_TOPICS, 3000)}

    monkeypatch.setattr(bench, "run_graph", run_graph)
    with pytest.raises(GraphError, match="stalled"):
        bench.bench_graph(bench.QUICK, pingpong, DEFAULT_RT_PRIORITY, lambda line: None, tmp_path)


@pytest.mark.e2e
def test_a_hung_measurement_is_recorded_and_ended_with_the_processes_it_started(tmp_path):
    pid_file = tmp_path / "child.pid"
    hangs = ("import pathlib, subprocess, sys, time\n"
             "child = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'],\n"
             "                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)\n"
             f"pathlib.Path({str(pid_file)!r}).write_text(str(child.pid))\n"
             "time.sleep(60)\n")
    assert bench.measure_in_subprocess([sys.executable, "-c", hangs], timeout=2.0) == \
        {"outcome": "hung after 2 s"}
    status = Path(f"/proc/{pid_file.read_text()}/status")
    deadline = time.monotonic() + 5.0
    while _running(status) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _running(status)


def _running(status: Path) -> bool:
    """Whether the process of a /proc/PID/status is alive (a zombie has ended)."""
    try:
        return "\tZ" not in next(line for line in status.read_text().splitlines()
                                 if line.startswith("State:"))
    except FileNotFoundError:
        return False


def test_a_failed_measurement_is_recorded_with_its_last_line():
    fails = "import sys; print('starting', file=sys.stderr); sys.exit('error: no round trip')"
    assert bench.measure_in_subprocess([sys.executable, "-c", fails], timeout=30.0) == \
        {"outcome": "failed with status 1: error: no round trip"}


def test_a_measurement_that_ran_is_recorded_with_its_figures():
    runs = "import json; print(json.dumps({'round_trips_per_s': 3000.0}))"
    assert bench.measure_in_subprocess([sys.executable, "-c", runs], timeout=30.0) == \
        {"outcome": "ran", "round_trips_per_s": 3000.0}
