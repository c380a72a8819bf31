"""exo run --foxglove through the graph: a client on ``websockets`` gets every
/joint_states sample and switches the law; bad clients leave the run as it is."""
import signal
import subprocess
import sys
import threading
import time

import pytest
from websockets.exceptions import ConnectionClosed, InvalidStatus

from exo_bringup.live_view import READ_ONLY, SERVED_TOPICS
from tests.exo_bringup.foxglove_client import (
    Client,
    _data_on,
    _free_port,
    _reply,
    _stamp_ns,
    _status,
)

DT_NS = 1_000_000

def _diagnostic_law(payload: bytes):
    """The law an exo_controller switch report on /diagnostics names, if it is one."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    for status in deserialize_message(payload, DiagnosticArray).status:
        if status.name == "exo_controller: controller_type":
            return {kv.key: kv.value for kv in status.values}["controller_type"]
    return None


def _printed_url(stderr) -> str:
    """The URL exo run prints for the live view (its first lines on stderr)."""
    for line in stderr:
        if line.startswith("foxglove: ws://"):
            return line.split()[1]
    raise AssertionError("exo run printed no foxglove: ws://... line")


@pytest.mark.ros
def test_a_client_gets_every_joint_state_for_a_second_and_switches_the_law(tmp_path):
    """With --foxglove-allow-set; the client opens the URL printed, as a page (Origin
    null, as a sandboxed frame or perhaps Foxglove's desktop app sends)."""
    port = _free_port()
    process = subprocess.Popen(
        [sys.executable, "-m", "exo_cli", "run", "--scenario", "paper_nominal",
         "--controller", "sm_adrc", "--duration", "60", "--foxglove", str(port),
         "--foxglove-allow-set", "--out", str(tmp_path / "out")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        url = _printed_url(process.stderr)
        assert url.startswith(f"ws://127.0.0.1:{port}/?token=")
        client = Client(port, url=url, origin="null")
        # /joint_states alone for the gaps: with every topic, a client lagging on a
        # loaded machine loses the oldest of ~6 messages a sample at several kHz
        client.subscribe("/joint_states")
        first = _stamp_ns(client.until(_data_on("/joint_states"), timeout=90))
        stamps, end = [first], time.monotonic() + 1.0
        while time.monotonic() < end:
            stamps.append(_stamp_ns(client.until(_data_on("/joint_states"))))
        assert len(stamps) > 1
        gaps = [b - a for a, b in zip(stamps, stamps[1:], strict=False)]
        assert gaps == [DT_NS] * len(gaps)  # every sample, none twice
        client.subscribe("/diagnostics")  # in before the reply to the get below

        client.send(op="getParameters", parameterNames=[], id="all")
        values = client.until(_reply("all"))
        assert values["exo_controller.controller_type"] == "sm_adrc"
        assert values["exo_controller.pd.kp"] == [1600.0, 1600.0]

        client.send(op="setParameters", id="bad", parameters=[
            {"name": "exo_controller.controller_type", "value": "bang_bang"}])
        status, answered = client.until_each(_status, _reply("bad"))  # in either order
        assert status["level"] == 2  # error
        assert "bang_bang" in status["message"] and "expected one of" in status["message"]
        assert answered == {"exo_controller.controller_type": "sm_adrc"}

        client.send(op="setParameters", id="good", parameters=[
            {"name": "exo_controller.controller_type", "value": "pd_adrc"}])
        # the reply, and the controller's report of the switch on /diagnostics, which can
        # come first
        answered, law = client.until_each(_reply("good"), lambda m: _diagnostic_law(m[2]) if
                                          m[:2] == ("data", "/diagnostics") else None)
        assert answered == {"exo_controller.controller_type": "pd_adrc"}
        assert law == "pd_adrc"
        client.close()
    finally:
        process.send_signal(signal.SIGINT)
        _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stderr


def _reported(view, ports):
    ports.put(view.port)
    return view


@pytest.mark.ros
@pytest.mark.slow
def test_bad_clients_leave_the_run_as_it_is_without_them(tmp_path, monkeypatch):
    """Recorded too: the live view then takes the graph's topics from the recorder's
    subscriptions."""
    import queue

    from exo_bringup import orchestrator
    from exo_bringup.orchestrator import RunRequest, run_graph
    from exo_sim.offline import run_offline
    from exo_sim.scenario import load_scenario

    ports = queue.Queue()  # the port the run's view bound (port 0: no other can take it)
    made = orchestrator._live_view
    monkeypatch.setattr(orchestrator, "_live_view", lambda *args: _reported(made(*args), ports))
    errors = []

    def clients():
        try:
            port = ports.get(timeout=90)
            good = Client(port)
            good.subscribe(*SERVED_TOPICS)
            good.until(_data_on("/joint_states"), timeout=90)
            for payload in ("{not json", b"\x02\x00\x00", "y" * 100_000):
                bad = Client(port)
                bad.ws.send(payload)
                with pytest.raises(ConnectionClosed):
                    while True:
                        bad.ws.recv(timeout=10)
            with pytest.raises(InvalidStatus):  # a page without the token
                Client(port, origin="https://evil.example")
            # read-only without --foxglove-allow-set: the law stays (the figures below)
            good.send(op="setParameters", id="set", parameters=[
                {"name": "exo_controller.controller_type", "value": "pd_adrc"}])
            assert READ_ONLY in good.until(_status)["message"]
            good.until(_data_on("/joint_states"))  # still served
            good.close()
        except BaseException as err:  # reported by the test's own thread
            errors.append(err)

    thread = threading.Thread(target=clients, daemon=True)
    thread.start()
    # long enough (lockstep, a few kHz) to outlast the clients' handshakes on a busy machine
    duration = 40.0
    document = run_graph(RunRequest(load_scenario("paper_nominal"), "sm_adrc",
                                    duration=duration, bag=tmp_path / "bag", out=tmp_path,
                                    foxglove_port=0))
    thread.join(30)
    assert not errors, errors
    assert document["foxglove"]["clients_disconnected"] == {
        "garbage message (not JSON)": 1, "binary message": 1, "oversized frame": 1,
        "origin not allowed": 1}
    assert document["foxglove"]["parameter_sets_read_only"] == 1
    assert document["foxglove"]["parameters_accepted"] == 0
    log = (tmp_path / "logs" / "foxglove.log").read_text().splitlines()
    assert len(log) == 5 and "origin not allowed: Origin 'https://evil.example'" in log[3]
    assert document["bag_complete"]
    # through the recorder
    assert document["foxglove"]["logged"]["/joint_states"] >= document["samples"]
    offline = run_offline(load_scenario("paper_nominal"), "sm_adrc", duration)
    assert document["samples"] == offline.samples
    for joint in ("hip", "knee"):
        for index, value in offline.joints[joint].items():
            assert document["joints"][joint][index] == pytest.approx(value, rel=1e-9)
