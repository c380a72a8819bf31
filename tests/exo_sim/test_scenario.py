"""Scenario loading: the defaults file against the schemas, and --params-file layering."""
import pytest

from exo_common.data import config_dir
from exo_common.params import resolve
from exo_controller.adrc import AdrcGains
from exo_plant.actuator import ActuatorParams
from exo_plant.encoder import EncoderParams
from exo_plant.friction import JointFriction
from exo_plant.model import PlantParams
from exo_plant.simulator import Disturbance
from exo_sim.scenario import (
    DEFAULTS_FILE,
    NODE_SPECS,
    ROS_BUILTIN_PARAMS,
    ScenarioError,
    layer_parameter_files,
    load_scenario,
)


@pytest.fixture(scope="module")
def defaults_file():
    """{node: {name: value}} of config/exo_defaults.yaml, the wildcard section spread."""
    merged, _ = layer_parameter_files([config_dir() / DEFAULTS_FILE])
    return {node: {k: v for k, v in values.items() if k not in ROS_BUILTIN_PARAMS}
            for node, values in merged.items()}


def test_the_defaults_file_sets_parameters_of_every_node(defaults_file):
    assert all(defaults_file[node] for node in NODE_SPECS)


def test_every_value_of_the_defaults_file_is_its_schema_default(defaults_file):
    differing = []
    for node, values in defaults_file.items():
        specs = {spec.name: spec for spec in NODE_SPECS[node]}
        for name, value in values.items():
            spec = specs[name]
            if spec.validate(value, strict=True) != spec.validate(spec.default):
                differing.append(f"{node}.{name}: file {value!r}, schema {spec.default!r}")
    assert differing == []


_NODE_CLASSES = {"exo_plant": ("exo_plant.node", "PlantNode"),
                 "exo_trajectory": ("exo_trajectory.node", "TrajectoryNode"),
                 "exo_controller": ("exo_controller.node", "ControllerNode"),
                 "exo_metrics": ("exo_metrics.node", "MetricsNode")}


@pytest.mark.ros
@pytest.mark.parametrize("node", NODE_SPECS)
def test_a_node_started_without_a_parameter_file_runs_what_the_defaults_file_says(
        node, defaults_file, graph):
    import importlib

    module, name = _NODE_CLASSES[node]
    started = getattr(importlib.import_module(module), name)(context=graph.context)
    try:
        declared = {spec.name: started.get_parameter(spec.name).value
                    for spec in NODE_SPECS[node]}
    finally:
        started.destroy_node()
    expected = resolve(NODE_SPECS[node], defaults_file[node], strict=True)
    assert {k: list(v) if isinstance(v, (list, tuple)) or hasattr(v, "tolist") else v
            for k, v in declared.items()} == expected


@pytest.mark.parametrize("text, line", [
    ("exo_controller:\n  ros__parameters:\n    pd: {kp: &k [1.0, 1.0], kd: *k}\n", 3),
    ("exo_plant:\n  ros__parameters:\n    clock_period: !!float 1\n", 3),
])
def test_what_ros_2_reads_otherwise_is_refused_naming_the_line(tmp_path, text, line):
    """rcl refuses anchors and aliases and ignores tags: offline and graph would differ."""
    path = _params_file(tmp_path, text)
    with pytest.raises(ScenarioError, match=f"^{path}: line {line}, .* not read by ROS 2$"):
        load_scenario("paper_nominal", params_files=(path,))


def test_a_file_that_is_not_utf8_is_refused_naming_it(tmp_path):
    path = tmp_path / "latin1.yaml"
    path.write_bytes("# caf\xe9\n".encode("latin-1"))
    with pytest.raises(ScenarioError, match=f"^{path}: not UTF-8 text"):
        load_scenario("paper_nominal", params_files=(path,))


def test_two_sections_of_one_node_merge_as_in_rcl(tmp_path):
    path = _params_file(tmp_path, "exo_plant:\n  ros__parameters: {clock_period: 0.05}\n"
                                  "/exo_plant:\n  ros__parameters: {command_timeout: 0.05}\n")
    plant = load_scenario("paper_nominal", params_files=(path,)).parameters["exo_plant"]
    assert (plant["clock_period"], plant["command_timeout"]) == (0.05, 0.05)


def test_the_cores_dataclasses_default_to_the_defaults_file(defaults_file):
    scenario = load_scenario("paper_nominal")
    assert PlantParams() == scenario.plant.model.params == scenario.controller.nominal_model
    assert PlantParams().variant == defaults_file["exo_plant"]["model.variant"] == "textbook"
    assert AdrcGains() == scenario.controller.gains
    assert AdrcGains().b0 == tuple(defaults_file["exo_controller"]["b0"])
    assert Disturbance() == scenario.plant.disturbance
    assert ActuatorParams() == scenario.plant.actuator and scenario.plant.actuator.ideal
    assert JointFriction() == scenario.plant.friction and scenario.plant.friction.ideal
    assert EncoderParams() == scenario.plant.encoder and scenario.plant.encoder.ideal


def _params_file(tmp_path, text, name="params.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_a_params_file_is_layered_after_the_scenarios_files(tmp_path):
    path = _params_file(tmp_path, "exo_plant:\n  ros__parameters:\n"
                                  "    disturbance: {joint: hip, magnitude: 1.5}\n")
    scenario = load_scenario("paper_knee_disturbance", params_files=(path,))
    disturbance = scenario.plant.disturbance
    # joint: the scenario's knee overridden; type: the scenario's, kept
    assert (disturbance.type, disturbance.joint, disturbance.magnitude) == \
        ("step_torque", "hip", 1.5)
    assert scenario.files[-1] == path
    assert scenario.files[:-1] == load_scenario("paper_knee_disturbance").files


def test_of_two_params_files_the_later_wins(tmp_path):
    first = _params_file(tmp_path, "exo_controller:\n  ros__parameters:\n"
                                   "    pd: {kp: [100.0, 200.0], kd: [10.0, 20.0]}\n", "a.yaml")
    second = _params_file(tmp_path, "exo_controller:\n  ros__parameters:\n"
                                    "    pd: {kp: [300.0, 400.0]}\n", "b.yaml")
    gains = load_scenario("paper_nominal", params_files=(first, second)).controller.gains
    assert (gains.kp, gains.kd) == ((300.0, 400.0), (10.0, 20.0))


def test_the_command_lines_overrides_win_over_a_params_file(tmp_path):
    path = _params_file(tmp_path, "exo_trajectory:\n  ros__parameters: {duration: 3.0}\n")
    scenario = load_scenario("paper_nominal", {"exo_trajectory": {"duration": 1.0}},
                             params_files=(path,))
    assert scenario.trajectory.duration == 1.0
    assert load_scenario("paper_nominal", params_files=(path,)).trajectory.duration == 3.0


def test_a_params_files_wildcard_section_reaches_every_node(tmp_path):
    path = _params_file(tmp_path, "/**:\n  ros__parameters: {dt: 0.002}\n")
    scenario = load_scenario("paper_nominal", params_files=(path,))
    assert scenario.plant.dt == scenario.controller.dt == scenario.metrics["dt"] == 0.002


@pytest.mark.parametrize("text, fragments", [
    ("exo_controller:\n  ros__parameters:\n    pd: {kpp: [1.0, 1.0]}\n",
     ("exo_controller.pd.kpp", "not a parameter of exo_controller")),
    ("exo_controller:\n  ros__parameters:\n    pd: {kp: [600.0, -1.0]}\n",
     ("exo_controller.pd.kp", "> 0")),
    ("exo_plant:\n  ros__parameters:\n    substeps: 2.0\n", ("exo_plant.substeps", "integer")),
    ("exo_plant:\n  ros__parameters:\n    mode: realtime\n",
     ("exo_plant.mode", "set for each run by --mode")),
    ("exo_planet:\n  ros__parameters: {}\n", ("exo_planet", "unknown node")),
    ("exo_plant:\n  ros__parameters:\n    actuator: {bandwidth: [100.0, -1.0]}\n",
     ("exo_plant.actuator.bandwidth", "each >= 0")),
    ("exo_plant:\n  ros__parameters:\n    command_delay: 1.5\n",
     ("exo_plant.command_delay", "an integer >= 0")),
    ("exo_plant:\n  ros__parameters:\n    friction: {velocity_scale: 0.0}\n",
     ("exo_plant.friction.velocity_scale", "> 0")),
    ("exo_plant:\n  ros__parameters:\n    encoder: {noise: [0.5, 0.0]}\n",
     ("exo_plant.encoder.noise", "<= 0.1")),
    ("exo_plant:\n  ros__parameters:\n    substeps: [1\n", ("line 4", "malformed YAML")),
])
def test_a_bad_params_file_is_refused_naming_the_file_and_the_key(tmp_path, text, fragments):
    path = _params_file(tmp_path, text)
    with pytest.raises(ScenarioError) as refused:
        load_scenario("paper_nominal", params_files=(path,))
    message = str(refused.value)
    assert message.startswith(f"{path}: ") and "\n" not in message
    for fragment in fragments:
        assert fragment in message


def test_a_missing_params_file_is_refused_naming_it(tmp_path):
    path = tmp_path / "absent.yaml"
    with pytest.raises(ScenarioError, match=f"^{path}: cannot read"):
        load_scenario("paper_nominal", params_files=(path,))


def test_forward_effort_set_in_the_wildcard_section_reaches_the_controller_and_the_plant(
        tmp_path):
    path = _params_file(tmp_path, "/**:\n  ros__parameters:\n    command_interface: "
                                  "forward_effort\n    forward_effort: {topic: /leg/commands}\n")
    scenario = load_scenario("paper_nominal", params_files=(path,))
    for node in ("exo_controller", "exo_plant"):
        assert scenario.parameters[node]["command_interface"] == "forward_effort"
        assert scenario.parameters[node]["forward_effort.topic"] == "/leg/commands"


@pytest.mark.parametrize("text, key", [
    ("exo_plant:\n  ros__parameters: {command_interface: forward_effort}\n",
     "exo_plant.command_interface: expected exo_controller's command_interface "
     "('joint_command'; set both, or in /**), got 'forward_effort'"),
    ("/**:\n  ros__parameters: {command_interface: forward_effort}\nexo_controller:\n"
     "  ros__parameters:\n    forward_effort: {topic: /other/commands}\n",
     "exo_controller.forward_effort.topic: expected exo_plant's forward_effort.topic "
     "('/effort_controller/commands'; set both, or in /**), got '/other/commands'"),
])
def test_a_command_interface_the_two_nodes_do_not_share_is_refused_naming_file_and_key(
        tmp_path, text, key):
    """The value given last (here the user's file, not the defaults) is the one named."""
    path = _params_file(tmp_path, text)
    with pytest.raises(ScenarioError) as refused:
        load_scenario("paper_nominal", params_files=(path,))
    assert str(refused.value) == f"{path}: {key}"


def test_the_topic_is_the_plants_concern_only_in_forward_effort(tmp_path):
    path = _params_file(tmp_path, "exo_plant:\n  ros__parameters:\n"
                                  "    forward_effort: {topic: /other/commands}\n")
    assert load_scenario("paper_nominal", params_files=(path,))


@pytest.mark.parametrize("topic", ["effort_controller/commands", "/a b", "/a//b", "/a__b",
                                   "/1st", "/a/"])
def test_a_forward_effort_topic_that_is_no_absolute_topic_name_is_refused(tmp_path, topic):
    path = _params_file(tmp_path, f"/**:\n  ros__parameters:\n    forward_effort: "
                                  f"{{topic: '{topic}'}}\n")
    with pytest.raises(ScenarioError, match=r"forward_effort\.topic: expected a string "
                                            "matching"):
        load_scenario("paper_nominal", params_files=(path,))


@pytest.mark.parametrize("topic", ["/joint_command", "/joint_states", "/clock", "/tf"])
def test_a_forward_effort_topic_on_one_of_the_graphs_own_topics_is_refused(tmp_path, topic):
    path = _params_file(tmp_path, f"/**:\n  ros__parameters:\n    forward_effort: "
                                  f"{{topic: '{topic}'}}\n")
    with pytest.raises(ScenarioError, match=r"forward_effort\.topic: expected a string "
                                            r"matching .*, other than /joint_states, "
                                            r"/joint_command, .*, got '" + topic + "'"):
        load_scenario("paper_nominal", params_files=(path,))
