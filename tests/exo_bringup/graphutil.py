"""Helpers of the end-to-end tests that start `exo run` as a process of its own."""
import os
import signal
import subprocess
import sys
import time

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def children_of(tmp_path):
    """Node processes whose command line names this test's output directory."""
    found = subprocess.run(["pgrep", "-f", str(tmp_path)], capture_output=True, text=True)
    return [int(pid) for pid in found.stdout.split()]


def sigint_as_in_a_terminal():
    """A terminal's command has SIGINT at its default; a suite run in the background of a
    script inherits it ignored, and exo run, rightly, keeps ignoring it."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start_exo_run(tmp_path, *extra, env=None):
    process = subprocess.Popen(
        [sys.executable, "-m", "exo_cli", "run", "--scenario", "paper_nominal",
         "--duration", "60", "--out", str(tmp_path / "out"), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        preexec_fn=sigint_as_in_a_terminal)
    plant_log = tmp_path / "out" / "logs" / "exo_plant.log"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # until the plant has started the run (it logs it)
        if plant_log.is_file() and "] [exo_plant]: started: " in plant_log.read_text():
            break
        assert process.poll() is None, process.communicate()
        time.sleep(0.1)
    else:
        pytest.fail("exo run did not start its run within 60 s")
    time.sleep(1.0)  # a second of samples
    return process


def kill_controller(process, tmp_path) -> str:
    """kill -9 the controller of a running ``exo run``; its stderr once it has ended (exit 1
    with a one-line reason and no node left behind are checked here)."""
    controller = subprocess.run(["pgrep", "-f", f"exo_controller.node.*{tmp_path}"],
                                capture_output=True, text=True).stdout.split()
    assert controller, "the controller process was not found"
    os.kill(int(controller[0]), signal.SIGKILL)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 1
    assert "exo: error: exo_controller exited with status -9" in stderr.strip().splitlines()[-1]
    assert "Traceback" not in stderr
    assert children_of(tmp_path / "out") == []
    return stderr


def bag_joint_states(bag, topic="/joint_states"):
    """(stamp ns, effort) of every JointState on topic in the bag, read with the mcap reader."""
    (path,) = bag.glob("*.mcap")
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        return [(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec, tuple(msg.effort))
                for _, _, _, msg in reader.iter_decoded_messages(topics=[topic])]
