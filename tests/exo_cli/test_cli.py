"""The command line: bad input gives one line and exit status 2; runs write metrics.json."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from exo_sim.scenario import config_dir, load_scenario
from tests.cliutil import exo

EXO_SCRIPT = Path(sys.executable).parent / "exo"  # the console script pip installed


@pytest.fixture
def config(tmp_path):
    """A copy of config/ to break on purpose."""
    copy = tmp_path / "config"
    shutil.copytree(config_dir(), copy)
    return copy


def _assert_one_line_error(result, *fragments):
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


def _scenario(config, name, text):
    """Write scenario ``name`` (it applies on top of the defaults, as every scenario)."""
    path = config / "scenarios" / f"{name}.yaml"
    path.write_text(text)
    return path


def _assert_refused(config, text, *fragments):
    """A scenario file holding ``text`` makes exo offline exit 2 with one line naming the
    file and ``fragments``."""
    path = _scenario(config, "refused", text)
    _assert_one_line_error(exo("offline", "--scenario", "refused", config=config), str(path),
                           *fragments)


def test_the_console_script_exits_2_with_one_line_on_a_usage_error():
    result = subprocess.run([str(EXO_SCRIPT), "offline", "--scenario", "moonwalk"],
                            capture_output=True, text=True, timeout=120)
    _assert_one_line_error(result, "moonwalk", "paper_nominal")


def test_python_m_exo_cli_runs_and_writes_metrics_json(tmp_path):
    result = subprocess.run([sys.executable, "-m", "exo_cli", "offline", "--scenario",
                             "paper_nominal", "--duration", "0.2", "--out", str(tmp_path)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert json.loads((tmp_path / "metrics.json").read_text())["samples"] == 200
    assert f"wrote {tmp_path / 'metrics.json'}" in result.stdout


def test_unknown_scenario_exits_2_with_one_line():
    _assert_one_line_error(exo("offline", "--scenario", "moonwalk"), "moonwalk",
                           "paper_nominal")


def test_malformed_yaml_names_the_file_and_line(config):
    _assert_refused(config, "exo_plant:\n  ros__parameters:\n    substeps: [1\n", "line 4")


def test_out_of_range_value_names_the_file_and_key(config):
    _assert_refused(config, "exo_controller:\n  ros__parameters:\n    pd: {kp: [600.0, -1.0]}\n",
                    "exo_controller.pd.kp", "> 0")


def test_unknown_key_names_the_file_and_key(config):
    _assert_refused(config, "exo_controller:\n  ros__parameters:\n    pd: {kpp: [600.0, 1.0]}\n",
                    "exo_controller.pd.kpp")


def test_integer_for_a_double_is_refused_as_ros_2_would(config):
    _assert_refused(config, "exo_plant:\n  ros__parameters:\n    disturbance: {start_time: 2}\n",
                    "exo_plant.disturbance.start_time", "decimal point")


def test_unknown_node_is_refused(config):
    _assert_refused(config, "exo_planet:\n  ros__parameters: {}\n", "exo_planet")


def test_scenarios_lists_each_with_its_description():
    result = exo("scenarios")
    assert result.returncode == 0
    lines = result.stdout.strip().splitlines()
    names = [line.split()[0] for line in lines]
    assert names == sorted(["paper_nominal", "paper_hip_disturbance", "paper_knee_disturbance",
                            "paper_match_nominal", "paper_match_hip_disturbance",
                            "paper_match_knee_disturbance", "stride_nominal",
                            "stride_hip_disturbance", "stride_knee_disturbance",
                            "clinical_stride", "clinical_realistic", "clinical_uncertain"])
    assert all(len(line.split(None, 1)) == 2 for line in lines)


def test_urdf_prints_the_scenarios_leg_with_the_patients_model(tmp_path):
    import xml.etree.ElementTree as ET

    patient = tmp_path / "patient.yaml"
    patient.write_text("exo_plant:\n  ros__parameters:\n    model.L2: 0.41\n")
    result = exo("urdf", "--scenario", "clinical_uncertain", "--params-file", str(patient))
    assert result.returncode == 0, result.stderr
    robot = ET.fromstring(result.stdout)
    assert robot.find("joint[@name='ankle']/origin").get("xyz") == "0.0 0.0 -0.41"


def test_urdf_of_an_unknown_scenario_is_one_line_exit_2():
    _assert_one_line_error(exo("urdf", "--scenario", "nope"), "unknown scenario 'nope'")


def test_offline_writes_metrics_json_with_the_spec_schema(tmp_path):
    result = exo("offline", "--scenario", "paper_knee_disturbance", "--controller", "sm_adrc",
                  "--duration", "1.0", "--switch", "0.5=pd_adrc", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    document = json.loads((tmp_path / "metrics.json").read_text())
    assert {"scenario", "controller", "mode", "dt", "duration", "samples", "joints",
            "timing"} <= set(document)
    assert (document["scenario"], document["controller"], document["samples"]) == \
        ("paper_knee_disturbance", "sm_adrc", 1000)
    for joint in ("hip", "knee"):
        assert set(document["joints"][joint]) == {"rmse", "iae", "ise", "iau",
                                                  "max_abs_error", "tv_u"}
    assert document["switches"][0]["time"] == 0.5
    assert "RMSE" in result.stdout and str(tmp_path) in result.stdout


def test_bad_switch_option_exits_2_in_one_line():
    _assert_one_line_error(exo("offline", "--scenario", "paper_nominal", "--switch",
                                "soon=sm_adrc"), "--switch", "expected T=C")


def test_a_key_given_twice_is_refused(config):
    node = "exo_trajectory:\n  ros__parameters: {profile: cga_paper}\n"
    _assert_refused(config, node + node, "duplicate key 'exo_trajectory'")


def test_a_lookahead_shorter_than_the_clock_period_is_refused(config):
    _assert_refused(config, "exo_trajectory:\n  ros__parameters: {lookahead: 0.01}\n",
                    "exo_trajectory.lookahead", "clock_period")


def test_an_unstable_euler_observer_is_refused(config):
    _assert_refused(config, "exo_controller:\n  ros__parameters:\n"
                    "    eso: {discretization: euler, bandwidth: [3000.0, 98.0]}\n",
                    "exo_controller.eso.bandwidth", "w0 * dt = 3")  # stable below 2


@pytest.mark.parametrize("duration", ["inf", "nan", "0", "5000"])
def test_a_bad_duration_is_refused_in_one_line(duration):
    _assert_one_line_error(exo("offline", "--scenario", "paper_nominal", "--duration",
                                duration), "exo_trajectory.duration")


def test_bag_metrics_on_something_that_is_not_a_bag(tmp_path):
    _assert_one_line_error(exo("bag-metrics", str(tmp_path)), "not a rosbag2 bag")


def test_run_refuses_an_existing_bag_directory_before_starting(tmp_path):
    _assert_one_line_error(exo("run", "--scenario", "paper_nominal", "--bag", str(tmp_path)),
                           "already exists")


def test_run_refuses_an_invalid_domain(tmp_path):
    _assert_one_line_error(exo("run", "--scenario", "paper_nominal", "--out", str(tmp_path),
                                env={"ROS_DOMAIN_ID": "abc"}), "ROS_DOMAIN_ID")


@pytest.mark.parametrize("value", ["-1", "100", "high"])
def test_an_invalid_rt_priority_is_refused_in_one_line(value):
    result = exo("run", "--scenario", "paper_nominal", "--rt-priority", value)
    assert result.returncode == 2
    assert result.stderr.strip() == (f"exo: error: run: argument --rt-priority: expected "
                                      f"an integer in 0..99, got {value!r} (see exo run --help)")


def test_a_stride_blend_longer_than_its_period_is_refused_at_load(config):
    _assert_refused(config, "exo_trajectory:\n  ros__parameters:\n    profile: cga_stride\n"
                    "    stride: {period: 1.0, blend: 2.0}\n", "exo_trajectory.stride.blend")


def test_controller_limits_in_the_wrong_order_are_refused_at_load(config):
    _assert_refused(config, "exo_controller:\n  ros__parameters:\n"
                    "    limits: {position_min: [1.0, -1.0], position_max: [0.5, 0.0]}\n",
                    "exo_controller.limits.position_min")


@pytest.mark.parametrize("module, parameters, fragment", [
    ("exo_trajectory.node", "profile: cga_stride\n    stride: {period: 1.0, blend: 2.0}",
     "stride.blend"),
    ("exo_controller.node", "eso: {discretization: euler, bandwidth: [3000.0, 98.0]}",
     "w0 * dt = 3"),
    ("exo_plant.node", "dt: 0.0", "dt"),
])
@pytest.mark.ros
def test_a_node_started_alone_refuses_bad_parameters_in_one_line(tmp_path, module, parameters,
                                                                 fragment):
    """What a user sees starting a node's executable with a bad parameter file."""
    node = module.split(".")[0]
    params = tmp_path / "bad.yaml"
    params.write_text(f"{node}:\n  ros__parameters:\n    {parameters}\n")
    env = dict(os.environ, ROS_DOMAIN_ID="0", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    executable = Path(sys.executable).parent / node  # the node's console script
    result = subprocess.run([str(executable), "--ros-args", "--params-file", str(params)],
                            capture_output=True, text=True, env=env, timeout=60)
    assert result.returncode == 2, result.stderr
    lines = [line for line in result.stderr.strip().splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert fragment in lines[0]


def test_a_negative_payload_mass_is_refused(config):
    _assert_refused(config, "exo_plant:\n  ros__parameters:\n"
                    "    disturbance: {type: payload, magnitude: -50.0}\n",
                    "exo_plant.disturbance.magnitude", ">= 0")


def test_exponent_numbers_are_doubles_as_ros_2_reads_them(config):
    _scenario(config, "exponents",
              "exo_controller:\n  ros__parameters:\n    pd: {kp: [6e2, 6.0E2]}\n")
    assert load_scenario("exponents", directory=config).controller.gains.kp == (600.0, 600.0)


@pytest.mark.parametrize("node, key, value", [("exo_plant", "duration", "1.0"),
                                              ("exo_plant", "mode", "realtime"),
                                              ("exo_controller", "publish_observer", "true")])
def test_a_parameter_set_by_exo_run_is_refused_in_a_scenario_file(config, node, key, value):
    _assert_refused(config, f"{node}:\n  ros__parameters:\n    {key}: {value}\n",
                    f"{node}.{key}", "set for each run by")


def test_a_diverging_closed_loop_exits_1_and_says_so(config):
    _scenario(config, "diverging", "exo_controller:\n  ros__parameters:\n"
              "    b0_mode: scalar\n    b0: [0.000001, 0.000001]\n"
              "    torque_limit: [1.0e9, 1.0e9]\n")
    result = exo("offline", "--scenario", "diverging", config=config)
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == [result.stderr.strip()]
    assert "diverged" in result.stderr and "non-finite at t =" in result.stderr


def test_a_period_too_short_to_stamp_is_refused(config):
    _assert_refused(config, "/**:\n  ros__parameters:\n    dt: 1.0e-10\n", ".dt", "1e-05")


def _params_file(tmp_path, text):
    path = tmp_path / "params.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("command", [["offline"], ["run"], ["paper", "--duration", "4"]])
@pytest.mark.parametrize("text, fragments", [
    ("exo_controller:\n  ros__parameters:\n    pd: {kp: [600.0, -1.0]}\n",
     ("exo_controller.pd.kp", "> 0")),
    ("exo_controller:\n  ros__parameters:\n    pd: {kpp: [600.0, 1.0]}\n",
     ("exo_controller.pd.kpp", "not a parameter")),
    ("exo_controller:\n  ros__parameters:\n    publish_observer: true\n",
     ("exo_controller.publish_observer", "set for each run by --bag")),
])
def test_a_bad_params_file_exits_2_with_one_line_naming_the_file_and_key(tmp_path, command,
                                                                         text, fragments):
    path = _params_file(tmp_path, text)
    scenario = [] if command[0] == "paper" else ["--scenario", "paper_nominal"]
    result = exo(*command, *scenario, "--params-file", str(path), "--out", str(tmp_path))
    _assert_one_line_error(result, str(path), *fragments)


def test_a_missing_params_file_exits_2_naming_it(tmp_path):
    result = exo("offline", "--scenario", "paper_nominal", "--params-file",
                  str(tmp_path / "absent.yaml"))
    _assert_one_line_error(result, str(tmp_path / "absent.yaml"), "cannot read")


def test_offline_runs_the_params_files_values(tmp_path):
    from exo_sim.offline import run_offline

    path = _params_file(tmp_path, "exo_controller:\n  ros__parameters:\n"
                                  "    pd: {kp: [400.0, 900.0]}\n")
    result = exo("offline", "--scenario", "paper_nominal", "--controller", "pd_adrc",
                  "--duration", "0.5", "--params-file", str(path), "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    document = json.loads((tmp_path / "metrics.json").read_text())
    tuned = run_offline(load_scenario("paper_nominal", params_files=(path,)), "pd_adrc", 0.5)
    plain = run_offline(load_scenario("paper_nominal"), "pd_adrc", 0.5)
    assert document["joints"] == tuned.joints != plain.joints


@pytest.mark.parametrize("options, fragment", [
    (["--from-bags"], "--from-bags: not with --params-file"),
    (["--study"], "--params-file with --study"),
])
def test_paper_refuses_a_params_file_where_it_cannot_apply(tmp_path, options, fragment):
    path = _params_file(tmp_path, "exo_controller:\n  ros__parameters: {}\n")
    _assert_one_line_error(exo("paper", *options, "--params-file", str(path)), fragment)


@pytest.mark.parametrize("command", ["offline", "run", "paper"])
def test_params_file_is_documented_in_the_commands_help(command):
    result = exo(command, "--help")
    assert result.returncode == 0
    assert "--params-file FILE" in result.stdout and "--ros-args --params-file" in \
        " ".join(result.stdout.split())


def test_stability_exits_1_on_an_unstable_loop_and_writes_its_figure(tmp_path):
    result = exo("stability", "--scenario", "paper_match_nominal", "--controller", "pd_adrc",
                 "--every", "0.02", "--out", str(tmp_path))
    assert result.returncode == 1, result.stderr
    assert "UNSTABLE" in result.stdout and "unstable 0.3" in result.stdout
    report = json.loads((tmp_path / "stability.json").read_text())
    assert not report["stable"] and report["unstable_intervals"]
    assert (tmp_path / "stability.png").stat().st_size > 0


def test_stability_exits_0_on_a_stable_loop(tmp_path):
    result = exo("stability", "--scenario", "paper_nominal", "--controller", "pd_adrc",
                 "--every", "0.02", "--out", str(tmp_path))
    assert result.returncode == 0, result.stdout + result.stderr
    assert json.loads((tmp_path / "stability.json").read_text())["stable"]


def test_stability_refuses_an_analysis_step_below_dt_with_exit_2(tmp_path):
    result = exo("stability", "--scenario", "paper_nominal", "--every", "0.0001",
                 "--out", str(tmp_path))
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and "--every" in result.stderr
