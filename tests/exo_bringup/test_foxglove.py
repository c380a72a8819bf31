"""exo run --foxglove: the live view, seen by a client written on ``websockets`` that speaks
the Foxglove WebSocket protocol (subprotocol foxglove.sdk.v1)."""
import json
import math
import socket
import struct
import threading
import time
from types import SimpleNamespace

import foxglove
import pytest
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from exo_bringup.live_view import (
    READ_ONLY,
    SERVED_TOPICS,
    LiveView,
    ParameterRefused,
    ParameterRequest,
    from_client,
    ros_name,
)
from exo_cli.main import main
from exo_common.cdr import (
    EffortCommandEncoder,
    JointStateEncoder,
    decode_joint_state,
    encode_string,
    encode_tf_message,
)
from exo_common.data import config_dir
from exo_plant.kinematics import frame_transforms
from tests.exo_bringup.foxglove_client import SUBPROTOCOL, Client, _data_on, _reply, _status

DT_NS = 1_000_000
SAMPLES = 1000  # the run the view fixture serves: 1 s


@pytest.fixture
def view():
    live = LiveView("127.0.0.1", 0, "<robot name='leg'/>", 0.54, 0.48, DT_NS, SAMPLES)
    yield live
    live.close()


def _subscribed(view, *topics, timeout: float = 10.0) -> None:
    """Until the client's subscriptions have reached the server."""
    deadline = time.monotonic() + timeout
    while not all(view.channels[topic].has_sinks() for topic in topics):
        assert time.monotonic() < deadline, f"no subscriber to {topics} after {timeout} s"
        time.sleep(0.01)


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
        assert client.until(_data_on("/robot_description")) == encode_string(
            "<robot name='leg'/>")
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
        _subscribed(view, "/tf", "/exo/live/reference", "/exo/live/error")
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
        _subscribed(view, "/joint_states")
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
        raw.sendall(b"GET / HTTP/1.1\r\nHost: 127.0.0.1:%d\r\nUpgrade: websocket\r\n"
                    % view.port +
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


def _chunk_cdr(count: int = 4) -> bytes:
    """/exo/reference bytes of samples 0..count-1: hip 0.1 k, knee -0.2 k, rates 1, -2."""
    from rclpy.serialization import serialize_message
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    chunk = JointTrajectory(joint_names=["hip", "knee"], points=[
        JointTrajectoryPoint(positions=[0.1 * k, -0.2 * k], velocities=[1.0, -2.0],
                             accelerations=[0.0, 0.0])
        for k in range(count)])
    for k, point in enumerate(chunk.points):
        point.time_from_start.nanosec = k * DT_NS
    return serialize_message(chunk)


def test_a_joint_state_refused_or_beyond_the_run_is_passed_on_derives_nothing_and_is_prompt(
        view):
    """A stamp of 2^31 - 1 s used to hold the loop for ~2e12 steps of the reference
    buffer; nor does any stray stamp move the timeline."""
    client = Client(view.port)
    derived = ("/tf", "/exo/live/reference", "/exo/live/error")
    try:
        client.subscribe(*derived)
        _subscribed(view, *derived)
        view.deliver("/exo/reference", _chunk_cdr())
        state = JointStateEncoder()
        far = (2**31 - 1, 0)
        refused = [state.encode(*far, (0.1, 0.2), (0.0, 0.0)),
                   state.encode(0, 2 * DT_NS, (math.nan, 0.2), (0.0, 0.0)),
                   JointStateEncoder(("a", "b")).encode(0, 2 * DT_NS, (0.1, 0.2)),
                   state.encode(0, 2 * DT_NS, (0.1, 0.2))[:20],  # malformed CDR
                   state.encode(0, (SAMPLES + 1) * DT_NS, (0.1, 0.2))]  # after the run
        started = time.perf_counter()
        for data in refused:
            view.deliver("/joint_states", data)
        view.deliver("/clock", b"\x00\x01\x00\x00" + struct.pack("<iI", *far))
        view.deliver("/joint_command", state.encode(*far, (), (), (1.0, 2.0)))
        view.deliver("/exo/eso", state.encode(*far, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)))
        assert time.perf_counter() - started < 0.5
        assert (view.malformed, view.time_ns) == (len(refused), 0)
        assert [view.logged[t] for t in derived] == [0, 0, 0]
        assert view.logged["/joint_states"] == len(refused)  # passed on as the graph has them
        # the reference is still there for the next good sample
        view.deliver("/joint_states", state.encode(0, 2 * DT_NS, (0.15, -0.35), (0.5, -1.0)))
        assert view.time_ns == 2 * DT_NS
        assert [view.logged[t] for t in derived] == [1, 1, 1]
    finally:
        client.close()


def test_only_the_controllers_parameters_that_change_live_can_be_set():
    assert ros_name("exo_controller.pd.kp") == "pd.kp"
    assert ros_name("exo_controller.controller_type") == "controller_type"
    for name, reason in [("use_sim_time", "not a parameter of exo_controller"),
                         ("exo_controller.use_sim_time", "not settable live"),
                         ("exo_controller.nothing", "not settable live"),
                         ("exo_controller.dt", "read-only"),
                         ("exo_controller.command_interface", "read-only")]:
        with pytest.raises(ParameterRefused, match=reason):
            ros_name(name)


def test_without_allow_set_a_set_is_refused_with_the_reason_and_nothing_is_queued(
        view, caplog):
    view.update_parameters({"exo_controller.controller_type": foxglove.Parameter(
        "exo_controller.controller_type", value="sm_adrc")})
    client = Client(view.port)
    stop = _turning(view)
    try:
        client.send(op="setParameters", id="set", parameters=[
            {"name": "exo_controller.controller_type", "value": "pd_adrc"}])
        found = {}  # the reply comes at once, the status at the loop's next turn

        def both(message):
            for key, accept in (("status", _status), ("reply", _reply("set"))):
                if (value := accept(message)) is not None:
                    found[key] = value
            return True if len(found) == 2 else None

        client.until(both)
        assert found["status"]["level"] == 2  # error
        assert found["status"]["message"] == (
            f"exo_controller.controller_type not set: {READ_ONLY}")
        assert "--foxglove-allow-set" in found["status"]["message"]
        assert found["reply"] == {"exo_controller.controller_type": "sm_adrc"}
        client.send(op="getParameters", parameterNames=[], id="get")  # still served
        assert client.until(_reply("get")) == {"exo_controller.controller_type": "sm_adrc"}
    finally:
        stop.set()
        client.close()
    assert view.pending() == []  # nothing went to the loop, so nothing to the controller
    summary = view.summary()
    assert (summary["allow_set"], summary["parameter_sets_read_only"]) == (False, 1)
    assert [r.getMessage() for r in caplog.records if "parameter set" in r.getMessage()] == [
        f"refused a parameter set: exo_controller.controller_type not set: {READ_ONLY}"]


def test_with_allow_set_a_set_goes_to_the_loop(monkeypatch):
    from exo_bringup import live_view

    monkeypatch.setattr(live_view, "PARAMETER_TIMEOUT_S", 0.5)  # no loop answers here
    settable = LiveView("127.0.0.1", 0, "<robot/>", 0.54, 0.48, DT_NS, SAMPLES,
                        allow_set=True)
    settable.update_parameters({})
    client = Client(settable.port)
    try:
        client.send(op="setParameters", id="set", parameters=[
            {"name": "exo_controller.controller_type", "value": "pd_adrc"}])
        client.until(_reply("set"))
        (request,) = settable.pending()
        assert (request.names, request.values) == (["exo_controller.controller_type"],
                                                   ["pd_adrc"])
        assert settable.summary()["parameter_sets_read_only"] == 0
    finally:
        client.close()
        settable.close()


def test_a_page_connects_with_the_token_or_from_a_listed_origin_only():
    guarded = LiveView("127.0.0.1", 0, "<robot/>", 0.54, 0.48, DT_NS, SAMPLES,
                       token="secret", origins=["https://listed.example"])
    url = f"ws://127.0.0.1:{guarded.port}"
    try:
        for origin, path in [("null", "/"), ("file://", "/"), ("https://evil.example", "/"),
                             ("null", "/?token=wrong")]:
            with pytest.raises(InvalidStatus) as refused:
                Client(guarded.port, url=url + path, origin=origin)
            assert refused.value.response.status_code == 403
        for origin, path in [("null", "/?token=secret"), ("https://listed.example", "/"),
                             (None, "/")]:
            Client(guarded.port, url=url + path, origin=origin).close()
        # a name made to resolve to this host (DNS rebinding), even with the token
        rebound = socket.create_connection(("127.0.0.1", guarded.port))
        with pytest.raises(InvalidStatus) as refused:
            connect(f"ws://evil.example:{guarded.port}/?token=secret", sock=rebound,
                    origin=f"http://evil.example:{guarded.port}", open_timeout=10)
        assert refused.value.response.status_code == 421
        assert b"host not allowed: Host 'evil.example:" in refused.value.response.body
        assert guarded.guard.refused == {"origin not allowed": 3, "wrong token": 1,
                                         "host not allowed": 1}
    finally:
        guarded.close()


def test_a_set_not_sent_in_time_is_cancelled_and_never_made(view, monkeypatch):
    from exo_bringup import live_view

    monkeypatch.setattr(live_view, "PARAMETER_TIMEOUT_S", 0.05)
    request = ParameterRequest(["exo_controller.pd.kp"], [[1.0, 1.0]])
    view.ask(request)  # no loop takes it
    assert request.state == "cancelled"
    assert view.pending() == [request] and not request.send()
    sent = ParameterRequest(["exo_controller.pd.kp"], [[1.0, 1.0]])
    assert sent.send() and not sent.cancel()  # the loop took it first


def test_with_forward_effort_the_effort_commands_are_served_in_place_of_joint_command():
    topic = "/effort_controller/commands"
    live = LiveView("127.0.0.1", 0, "<robot/>", 0.54, 0.48, DT_NS, SAMPLES, topic)
    served = [topic if t == "/joint_command" else t for t in SERVED_TOPICS]
    client = Client(live.port, served=served)
    try:
        assert client.channels[topic]["schemaName"] == "std_msgs/msg/Float64MultiArray"
        client.subscribe(topic)
        _subscribed(live, topic)
        command = EffortCommandEncoder().encode(0, 3 * DT_NS, (1.0, -2.0))
        live.deliver(topic, command)
        assert client.until(_data_on(topic)) == command
    finally:
        client.close()
        live.close()


class _Yield:
    def __await__(self):
        yield  # the task is suspended until the executor sends to it again


class _Executor:
    """rclpy's executor, as far as the feed's tasks need one: each send runs a task to its
    next suspension; an exception out of a task fails the test, as it would end spin()."""

    def __init__(self):
        self.tasks = []

    def create_task(self, coroutine):
        self.tasks.append(coroutine)

    def run(self):
        for task in list(self.tasks):
            try:
                task.send(None)
            except StopIteration:
                self.tasks.remove(task)


class _ControllerParameters:
    """exo_controller's parameter services: an AsyncParameterClient's calls."""

    def __init__(self):
        from rcl_interfaces.msg import ParameterValue

        self.values = {"pd.kp": ParameterValue(type=8, double_array_value=[1600.0, 1600.0]),
                       "controller_type": ParameterValue(type=4, string_value="sm_adrc"),
                       "dt": ParameterValue(type=3, double_value=0.001),
                       "use_sim_time": ParameterValue(type=1, bool_value=False),
                       "blob": ParameterValue(type=5, byte_array_value=[b"x"])}
        self.sets = []
        self.failure = None
        self.hold = False  # a set waits for the executor's next turn

    def services_are_ready(self):
        return True

    async def list_parameters(self):
        return SimpleNamespace(result=SimpleNamespace(names=list(self.values)))

    async def get_parameters(self, names):
        if self.failure is not None:
            raise self.failure
        return SimpleNamespace(values=[self.values[name] for name in names])

    async def set_parameters(self, parameters):
        from rcl_interfaces.msg import SetParametersResult

        self.sets.append(parameters)
        if self.hold:
            await _Yield()
        return SimpleNamespace(results=[SetParametersResult(successful=True)
                                        for _ in parameters])


@pytest.mark.ros
def test_the_feed_makes_one_set_at_a_time_refuses_what_is_not_settable_and_survives_errors(
        view):
    from rclpy.parameter import Parameter

    from exo_bringup.live_view_ros import LiveViewFeed

    controller, executor = _ControllerParameters(), _Executor()
    feed = LiveViewFeed(view, None, controller, executor,
                        shared=[topic for topic, _ in view.graph_topics])
    feed.drain()
    executor.run()
    assert view.parameters["exo_controller.controller_type"].get_value() == "sm_adrc"
    assert "exo_controller.blob" not in view.parameters  # a type the client cannot hold

    controller.hold = True
    first = ParameterRequest(["exo_controller.pd.kp"], [[400, 40]])
    view.requests.put(first)
    feed.drain()
    executor.run()  # sent; the answer pending
    later = [ParameterRequest(["exo_controller.pd.kp", "use_sim_time"], [[], True]),
             ParameterRequest(["exo_controller.use_sim_time", "exo_controller.dt",
                               "exo_controller.pd.kp"], [True, 0.002, [500.0, 50.0]])]
    cancelled = ParameterRequest(["exo_controller.controller_type"], ["pid"])
    cancelled.cancel()
    for request in [*later, cancelled]:
        view.requests.put(request)
    feed.drain()
    assert len(controller.sets) == 1 and len(executor.tasks) == 1  # behind the first
    executor.run()
    assert first.done.is_set() and not executor.tasks
    feed.drain()  # the later ones merged into one set, the cancelled one dropped
    executor.run()
    executor.run()
    assert len(controller.sets) == 2 and all(r.done.is_set() for r in later)
    (kp,) = controller.sets[1]
    assert (kp.name, kp.type_, kp.value) == ("pd.kp", Parameter.Type.DOUBLE_ARRAY,
                                             [500.0, 50.0])
    assert (feed.accepted, feed.refused) == (2, 3)  # use_sim_time twice, dt

    controller.failure = RuntimeError("service gone")
    view.watched.add("exo_controller.pd.kp")
    feed._refreshed = -math.inf
    feed.drain()
    executor.run()  # nothing raised out of the task
    failing = ParameterRequest(["exo_controller.pd.kp"], [[1.0, 1.0]])
    view.requests.put(failing)
    feed.drain()
    executor.run()
    executor.run()
    assert failing.done.is_set() and feed.failed == 2
    assert feed.summary()["parameter_requests_failed"] == 2


@pytest.mark.ros
def test_reference_chunks_are_drained_before_the_samples_that_need_them(view):
    """A sample whose chunk comes in the same drain still gets its reference and error:
    the feed's own subscriptions, and the recorder's (with --bag), take /exo/reference
    first."""
    from exo_bringup import recorder
    from exo_bringup.live_view_ros import LiveViewFeed

    subscribed = []
    node = SimpleNamespace(create_subscription=lambda _type, topic, *_, **_raw: subscribed.append(
        topic))
    LiveViewFeed(view, node, _ControllerParameters(), _Executor())
    assert subscribed[0] == "/exo/reference" and len(subscribed) == len(view.graph_topics)
    assert recorder.TOPICS[0][0] == "/exo/reference"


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


@pytest.mark.parametrize("flag", [["--foxglove-allow-set"],
                                  ["--foxglove-origin", "https://app.foxglove.dev"]])
def test_the_live_view_s_options_only_with_foxglove(tmp_path, capsys, flag):
    assert main(["run", "--scenario", "paper_nominal", *flag,
                 "--out", str(tmp_path / "a")]) == 2
    assert capsys.readouterr().err.strip() == f"exo: error: {flag[0]}: only with --foxglove"


def test_an_origin_with_a_path_is_refused_in_one_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as exited:
        main(["run", "--scenario", "paper_nominal", "--foxglove", "--foxglove-origin",
              "https://app.foxglove.dev/studio", "--out", str(tmp_path / "a")])
    assert exited.value.code == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "--foxglove-origin: 'https://app.foxglove.dev/studio': expected an origin" in line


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
