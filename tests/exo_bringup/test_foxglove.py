"""exo run --foxglove: the live view, seen by a client written on ``websockets`` that speaks
the Foxglove WebSocket protocol (subprotocol foxglove.sdk.v1)."""
import contextlib
import json
import signal
import socket
import struct
import subprocess
import sys
import threading
import time

import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from exo_bringup.live_view import SERVED_TOPICS, LiveView, ParameterRefused, from_client, string_cdr
from exo_cli.main import main
from exo_common.cdr import JointStateEncoder, decode_joint_state, encode_tf_message
from exo_common.data import config_dir
from exo_plant.kinematics import frame_transforms

SUBPROTOCOL = "foxglove.sdk.v1"
DT_NS = 1_000_000


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class Client:
    """A Foxglove WebSocket client: the channels the server advertises, subscriptions,
    message data (binary opcode 1) and the JSON ops."""

    def __init__(self, port: int, timeout: float = 60.0):
        deadline = time.monotonic() + timeout
        self._held = contextlib.ExitStack()
        while True:  # the server may not be up yet
            try:
                self.ws = self._held.enter_context(connect(
                    f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], max_size=None,
                    open_timeout=5))
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        self.info = json.loads(self.ws.recv(timeout=10))
        self.channels = {}  # topic: advertised channel
        while set(self.channels) != set(SERVED_TOPICS):
            message = self.ws.recv(timeout=10)
            if isinstance(message, str) and json.loads(message)["op"] == "advertise":
                for channel in json.loads(message)["channels"]:
                    self.channels[channel["topic"]] = channel
        self.topics = {}  # subscription id: topic

    def subscribe(self, *topics: str) -> None:
        for topic in topics:
            self.topics[self.channels[topic]["id"]] = topic
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": self.channels[t]["id"], "channelId": self.channels[t]["id"]}
            for t in topics]}))

    def send(self, **op) -> None:
        self.ws.send(json.dumps(op))

    def next(self, timeout: float = 10.0):
        """("data", topic, payload) or ("json", op dict); skips the time messages."""
        while True:
            message = self.ws.recv(timeout=timeout)
            if isinstance(message, str):
                return "json", json.loads(message)
            if message[0] == 1:
                (sub,) = struct.unpack_from("<I", message, 1)
                return "data", self.topics[sub], message[13:]

    def until(self, accept, timeout: float = 20.0):
        """The first message ``accept`` takes (returns not None for)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            found = accept(self.next(timeout=deadline - time.monotonic()))
            if found is not None:
                return found
        raise TimeoutError

    def close(self) -> None:
        self._held.close()


def _data_on(topic):
    return lambda message: message[2] if message[:2] == ("data", topic) else None


def _stamp_ns(payload: bytes) -> int:
    sec, nanosec = struct.unpack_from("<iI", payload, 4)
    return sec * 1_000_000_000 + nanosec


@pytest.fixture
def view():
    live = LiveView("127.0.0.1", 0, "<robot name='leg'/>", 0.54, 0.48, DT_NS)
    yield live
    live.close()


def _turning(view):
    """The orchestrator's loop, as far as the view needs one: a thread calling turn()."""
    stop = threading.Event()

    def loop():
        while not stop.is_set():
            view.turn()
            time.sleep(0.01)

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    return stop


# -- in process: the view alone ----------------------------------------------------------
def test_a_client_sees_every_topic_as_ros2_cdr_and_a_late_one_still_gets_the_urdf(view):
    client = Client(view.port)
    assert client.ws.subprotocol == SUBPROTOCOL
    assert set(client.info["capabilities"]) >= {"parameters", "time"}
    for channel in client.channels.values():
        assert (channel["encoding"], channel["schemaEncoding"]) == ("cdr", "ros2msg")
    assert client.channels["/joint_states"]["schemaName"] == "sensor_msgs/msg/JointState"
    assert client.channels["/tf"]["schema"].startswith("geometry_msgs/TransformStamped[]")
    stop = _turning(view)
    try:
        client.subscribe("/robot_description")  # long after the URDF was first logged
        assert client.until(_data_on("/robot_description")) == string_cdr("<robot name='leg'/>")
    finally:
        stop.set()
        client.close()


def test_tf_reference_and_error_come_from_each_joint_state(view):
    from rclpy.serialization import serialize_message
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    chunk = JointTrajectory(joint_names=["hip", "knee"], points=[
        JointTrajectoryPoint(positions=[0.1 * k, -0.2 * k], velocities=[1.0, -2.0],
                             accelerations=[0.0, 0.0])
        for k in range(4)])
    for k, point in enumerate(chunk.points):
        point.time_from_start.nanosec = k * DT_NS
    client = Client(view.port)
    try:
        client.subscribe("/tf", "/exo/live/reference", "/exo/live/error")
        time.sleep(0.5)  # the subscription reaches the server
        view.deliver("/exo/reference", serialize_message(chunk))
        state = JointStateEncoder().encode(0, 2 * DT_NS, (0.15, -0.35), (0.5, -1.0), (1.0, 2.0))
        view.deliver("/joint_states", state)
        assert client.until(_data_on("/tf")) == encode_tf_message(
            0, 2 * DT_NS, frame_transforms(0.54, 0.48, 0.15, -0.35))
        reference = client.until(_data_on("/exo/live/reference"))
        error = client.until(_data_on("/exo/live/error"))
    finally:
        client.close()
    sec, nanosec, names, position, velocity, _ = decode_joint_state(reference)
    assert (sec, nanosec, names) == (0, 2 * DT_NS, ["hip", "knee"])
    assert (position, velocity) == (pytest.approx((0.2, -0.4)), pytest.approx((1.0, -2.0)))
    sec, nanosec, _, position, velocity, _ = decode_joint_state(error)
    assert nanosec == 2 * DT_NS
    assert (position, velocity) == (pytest.approx((0.05, -0.05)), pytest.approx((0.5, -1.0)))


@pytest.mark.parametrize("send, reason", [
    (lambda ws: ws.send("{not json"), "garbage message (not JSON)"),
    (lambda ws: ws.send(json.dumps({"op": "advertise", "channels": []})),
     "garbage message (no op the server takes)"),
    (lambda ws: ws.send(b"\x01\x00\x00\x00\x00garbage"), "binary message"),
    (lambda ws: ws.send("x" * 70_000), "oversized frame"),
])
def test_a_client_sending_garbage_or_oversized_frames_is_disconnected_and_counted(
        view, send, reason):
    good, bad = Client(view.port), Client(view.port)
    try:
        good.subscribe("/joint_states")
        send(bad.ws)
        with pytest.raises(ConnectionClosed):
            while True:
                bad.ws.recv(timeout=10)
        assert view.guard.refused == {reason: 1}
        time.sleep(0.2)  # the subscription reaches the server
        sample = JointStateEncoder().encode(0, DT_NS, (0.1, 0.2), (0.0, 0.0), (1.0, 2.0))
        view.deliver("/joint_states", sample)
        assert good.until(_data_on("/joint_states")) == sample  # the other one is served
    finally:
        good.close()
    assert view.summary()["clients_disconnected"] == {reason: 1}


def test_a_silent_or_unmasked_client_is_disconnected_and_counted(view, monkeypatch):
    from exo_bringup import ws_guard

    monkeypatch.setattr(ws_guard, "HANDSHAKE_TIMEOUT_S", 0.2)
    with socket.create_connection(("127.0.0.1", view.port)) as silent:
        silent.settimeout(30)
        assert silent.recv(1) == b""  # closed by the relay
    with socket.create_connection(("127.0.0.1", view.port)) as raw:
        raw.settimeout(30)
        raw.sendall(b"GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\n"
                    b"Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
                    b"Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: foxglove.sdk.v1"
                    b"\r\n\r\n")
        raw.sendall(b"\x81\x02{}")  # a text frame without the mask clients must use
        while raw.recv(65536):
            pass
    assert view.guard.refused == {"no handshake": 1, "garbage frame (unmasked)": 1}


def test_a_client_value_becomes_the_ros_type_or_is_refused_with_the_type_expected():
    assert from_client(3, 600) == 600.0 and isinstance(from_client(3, 600), float)
    assert from_client(8, [400, 40.5]) == [400.0, 40.5]
    assert from_client(4, "pd_adrc") == "pd_adrc"
    assert from_client(1, True) is True
    for ros_type, value, expected in [(3, "fast", "a float"), (3, True, "a float"),
                                      (3, float("nan"), "a float"),
                                      (8, [1.0, "x"], "a list of floats"),
                                      (2, 1.5, "an integer"), (4, 3, "a string")]:
        with pytest.raises(ParameterRefused, match=f"expected {expected}, got"):
            from_client(ros_type, value)


def test_the_layout_parses_and_shows_only_topics_the_server_serves():
    layout = json.loads((config_dir() / "foxglove" / "exo_adrc.json").read_text())
    panels = layout["configById"]
    kinds = {panel_id.split("!")[0] for panel_id in panels}
    assert {"3D", "Plot", "Parameters"} <= kinds
    paths = [series["value"] for panel_id, config in panels.items()
             if panel_id.startswith("Plot!") for series in config["paths"]]
    shown = {path.split(".")[0] for path in paths}
    shown |= set(panels["3D!leg"]["topics"]) | {panels["RawMessages!indices"]["topicPath"]}
    assert shown <= set(SERVED_TOPICS)
    assert {"/joint_states", "/exo/live/reference", "/exo/live/error", "/exo/eso",
            "/robot_description", "/tf", "/exo/metrics"} <= shown

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(
            node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)  # every panel placed once


# -- the command line's refusals (no node starts) -------------------------------------------
def test_a_port_in_use_is_one_line_naming_it_and_exit_2(tmp_path, capsys):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        status = main(["run", "--scenario", "paper_nominal", "--foxglove", str(port),
                       "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2
    assert err[-1] == f"exo: error: --foxglove {port}: port {port} on 127.0.0.1 is in use"
    assert "Traceback" not in "\n".join(err)


def test_a_host_beyond_loopback_must_be_asked_for_and_is_told_it_has_no_authentication(
        tmp_path, capsys):
    assert main(["run", "--scenario", "paper_nominal", "--foxglove-host", "0.0.0.0",
                 "--out", str(tmp_path / "a")]) == 2
    assert capsys.readouterr().err.strip() == \
        "exo: error: --foxglove-host: only with --foxglove"
    with socket.socket() as taken:  # the run stops there: no node is started
        taken.bind(("0.0.0.0", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert main(["run", "--scenario", "paper_nominal", "--foxglove", str(port),
                     "--foxglove-host", "0.0.0.0", "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert "no authentication" in err.splitlines()[0]
    assert f"port {port} on 0.0.0.0 is in use" in err


# -- through the graph ---------------------------------------------------------------------
def _diagnostic_law(payload: bytes):
    """The law an exo_controller switch report on /diagnostics names, if it is one."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    for status in deserialize_message(payload, DiagnosticArray).status:
        if status.name == "exo_controller: controller_type":
            return {kv.key: kv.value for kv in status.values}["controller_type"]
    return None


@pytest.mark.ros
def test_a_client_gets_every_joint_state_for_a_second_and_switches_the_law(tmp_path):
    port = _free_port()
    process = subprocess.Popen(
        [sys.executable, "-m", "exo_cli", "run", "--scenario", "paper_nominal",
         "--controller", "sm_adrc", "--duration", "60", "--foxglove", str(port),
         "--out", str(tmp_path / "out")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        client = Client(port)
        client.subscribe(*SERVED_TOPICS)
        first = _stamp_ns(client.until(_data_on("/joint_states"), timeout=90))
        stamps, end = [first], time.monotonic() + 1.0
        while time.monotonic() < end:
            stamps.append(_stamp_ns(client.until(_data_on("/joint_states"))))
        assert len(stamps) > 1
        gaps = [b - a for a, b in zip(stamps, stamps[1:], strict=False)]
        assert gaps == [DT_NS] * len(gaps)  # every sample, none twice

        def reply(request_id):
            def accept(message):
                if message[0] == "json" and message[1].get("id") == request_id:
                    return {p["name"]: p["value"] for p in message[1]["parameters"]}
                return None
            return accept

        client.send(op="getParameters", parameterNames=[], id="all")
        values = client.until(reply("all"))
        assert values["exo_controller.controller_type"] == "sm_adrc"
        assert values["exo_controller.pd.kp"] == [1600.0, 1600.0]

        client.send(op="setParameters", id="bad", parameters=[
            {"name": "exo_controller.controller_type", "value": "bang_bang"}])
        status = client.until(lambda m: m[1] if m[0] == "json" and m[1]["op"] == "status"
                              else None)
        assert status["level"] == 2  # error
        assert "bang_bang" in status["message"] and "expected one of" in status["message"]
        assert client.until(reply("bad")) == {"exo_controller.controller_type": "sm_adrc"}

        client.send(op="setParameters", id="good", parameters=[
            {"name": "exo_controller.controller_type", "value": "pd_adrc"}])
        assert client.until(reply("good")) == {"exo_controller.controller_type": "pd_adrc"}
        # the controller reports the switch it made on /diagnostics
        assert client.until(lambda m: _diagnostic_law(m[2]) if m[:2] == (
            "data", "/diagnostics") else None) == "pd_adrc"
        client.close()
    finally:
        process.send_signal(signal.SIGINT)
        _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stderr


@pytest.mark.ros
def test_bad_clients_leave_the_run_as_it_is_without_them(tmp_path):
    """Recorded too: the live view then takes the graph's topics from the recorder's
    subscriptions."""
    from exo_bringup.orchestrator import RunRequest, run_graph
    from exo_sim.offline import run_offline
    from exo_sim.scenario import load_scenario

    port = _free_port()
    errors = []

    def clients():
        try:
            good = Client(port)
            good.subscribe(*SERVED_TOPICS)
            good.until(_data_on("/joint_states"), timeout=90)
            for payload in ("{not json", b"\x02\x00\x00", "y" * 100_000):
                bad = Client(port)
                bad.ws.send(payload)
                with pytest.raises(ConnectionClosed):
                    while True:
                        bad.ws.recv(timeout=10)
            good.until(_data_on("/joint_states"))  # still served
            good.close()
        except BaseException as err:  # reported by the test's own thread
            errors.append(err)

    thread = threading.Thread(target=clients, daemon=True)
    thread.start()
    document = run_graph(RunRequest(load_scenario("paper_nominal"), "sm_adrc",
                                    bag=tmp_path / "bag", out=tmp_path, foxglove_port=port))
    thread.join(30)
    assert not errors, errors
    assert document["foxglove"]["clients_disconnected"] == {
        "garbage message (not JSON)": 1, "binary message": 1, "oversized frame": 1}
    assert document["bag_complete"]
    assert document["foxglove"]["logged"]["/joint_states"] >= 8000  # through the recorder
    offline = run_offline(load_scenario("paper_nominal"), "sm_adrc")
    assert document["samples"] == offline.samples
    for joint in ("hip", "knee"):
        for index, value in offline.joints[joint].items():
            assert document["joints"][joint][index] == pytest.approx(value, rel=1e-9)
