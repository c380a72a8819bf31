"""exo_bench.live_view without running its graph runs: its client, and its pairs' figures."""
import json
import threading
import time

import pytest

from exo_bench import live_view as bench
from exo_bringup.live_view import SERVED_TOPICS, LiveView
from exo_common.cdr import JointStateEncoder


def test_the_client_subscribes_to_everything_and_times_its_first_joint_state(tmp_path):
    view = LiveView("127.0.0.1", 0, "<robot/>", 0.54, 0.48, 1_000_000, 1000)
    view.update_parameters({})  # what the loop does once the controller is up
    out = tmp_path / "client.json"
    thread = threading.Thread(target=bench.client, args=(view.port, out), daemon=True)
    thread.start()
    sample = JointStateEncoder().encode(0, 1_000_000, (0.1, 0.2), (0.0, 0.0), (1.0, 2.0))
    deadline = time.monotonic() + 30
    try:
        while view.channels["/joint_states"].has_sinks() is False:  # it has subscribed
            assert time.monotonic() < deadline
            time.sleep(0.01)
        before = time.time()
        view.deliver("/joint_states", sample)
        time.sleep(0.5)
    finally:
        view.close()
    thread.join(30)
    seen = json.loads(out.read_text())
    assert seen["first_joint_state_unix"] >= before
    assert set(seen["messages"]) == set(SERVED_TOPICS)
    assert seen["messages"]["/joint_states"] == 1


def _fake_run(latency_p99):
    def run(duration, folder, live):
        timing = {"latency_ms": {"p50": 0.2, "p99": latency_p99 if live else 1.0, "max": 2.0},
                  "tick_gap_ms": {"p99": 1.1}, "tick_lateness_ms": {"p99": 0.1},
                  "commands_missed_tick": 0, "stale_command_ticks": 3 if live else 2,
                  "achieved_rate_hz": 1000.0}
        result = {"metrics": {"timing": timing}, "cpu_s": 12.0 if live else 10.0}
        if live:
            result.update(first_frame_s=0.3, client_messages={})
        return result
    return run


def test_pairs_compare_with_and_without_by_ratio_against_the_goals(monkeypatch):
    monkeypatch.setattr(bench, "_run", _fake_run(1.1))
    document = bench.bench(2, 1.0, say=lambda line: None)
    ratios = document["median_ratios"]
    assert ratios["latency p99 ms"] == pytest.approx(1.1)
    assert ratios["commands missed tick"] == 1.0  # zero on both sides
    assert ratios["stale-command ticks"] == pytest.approx(1.5)
    assert ratios["cpu"] == pytest.approx(1.2)
    assert document["met"] == {"ratios": False, "first_frame": True}  # stale ticks: 1.5
    assert "first frame" in bench.table(document)
