"""Nothing outside this host reaches a run: the sockets every process listens on (network.py)
and an intruder on another host, a network namespace joined to this one by a veth pair
only, against the same intruder on this host (the positive control)."""
import ipaddress
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from exo_bringup.domain import lease_domain
from exo_bringup.network import (
    Endpoint,
    ExposedRun,
    _address,
    check_host_only,
    endpoints,
    is_loopback,
)
from tests.cliutil import exo
from tests.exo_bringup.graphutil import start_exo_run

INTRUDER = Path(__file__).with_name("intruder.py")
INTRUDER_SECONDS = 4.0


def test_proc_addresses_are_read_in_their_byte_order():
    assert _address("0100007F") == ipaddress.IPv4Address("127.0.0.1")
    assert _address("00000000000000000000000001000000") == ipaddress.IPv6Address("::1")
    assert _address("0202000A") == ipaddress.IPv4Address("10.0.2.2")


def test_the_sockets_of_a_process_are_found_with_their_addresses():
    sockets = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        sockets[0].bind(("127.0.0.1", 0))
        sockets[1].bind(("0.0.0.0", 0))
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        found = endpoints({"this": os.getpid()})
        wanted = {("udp", "127.0.0.1", sockets[0].getsockname()[1]),
                  ("udp", "0.0.0.0", sockets[1].getsockname()[1]),
                  ("tcp", "127.0.0.1", listener.getsockname()[1])}
        assert wanted <= {(e.protocol, str(e.address), e.port) for e in found}
        assert {e.process for e in found} == {"this"}
    finally:
        for each in (*sockets, listener):
            each.close()


def _endpoint(address, protocol="udp", port=7400, process="exo_plant"):
    return Endpoint(process, protocol, ipaddress.ip_address(address), port)


@pytest.mark.parametrize("host, loopback", [("127.0.0.1", True), ("127.0.0.2", True),
                                            ("::1", True), ("localhost", True),
                                            ("0.0.0.0", False), ("192.0.2.2", False),
                                            ("exo.example", False)])
def test_loopback_hosts_are_told_apart(host, loopback):
    assert is_loopback(host) is loopback


def test_loopback_and_multicast_groups_are_host_only_and_say_where():
    line = check_host_only([_endpoint("127.0.0.1"), _endpoint("239.255.0.1"),
                            _endpoint("::1", "tcp")], "fastdds.xml")
    assert line == ("network: host only: 3 sockets of the run, on 127.0.0.1, multicast group "
                    "239.255.0.1, ::1, and shared memory")


@pytest.mark.parametrize("address", ["0.0.0.0", "192.0.2.2", "::"])
def test_a_socket_beyond_loopback_is_refused_naming_the_profile_and_the_process(address):
    with pytest.raises(ExposedRun, match=r"profile user\.xml opens interfaces beyond this "
                                         r"host: 1 sockets of exo_metrics on "):
        check_host_only([_endpoint("127.0.0.1"), _endpoint(address, process="exo_metrics")],
                        "user.xml")


def test_a_tcp_port_opened_on_purpose_is_allowed_for_its_process_and_no_other():
    opened = {("exo_orchestrator", 8765)}
    found = [_endpoint("0.0.0.0", "tcp", 8765, "exo_orchestrator")]
    assert check_host_only(found, "p.xml", opened).startswith("network: host")
    for other in (_endpoint("0.0.0.0", "udp", 8765, "exo_orchestrator"),
                  _endpoint("0.0.0.0", "tcp", 8765, "exo_plant")):
        with pytest.raises(ExposedRun):
            check_host_only([other], "p.xml", opened)


# -- through real processes ------------------------------------------------------------------

def _ip(*args, namespace=None):
    command = ["ip", *(("netns", "exec", namespace, "ip") if namespace else ()), *args]
    return subprocess.run(command, capture_output=True, text=True)


@pytest.fixture
def remote_host():
    """A network namespace with a veth pair to this one and nothing else (no route out):
    its address and this host's, on a /30 of their own. Skips, saying why, where
    namespaces cannot be made."""
    if os.geteuid() != 0:
        pytest.skip("making a network namespace needs root (CI runs as root)")
    for tool in ("ip", "unshare"):
        if shutil.which(tool) is None:
            pytest.skip(f"no {tool} command to make a network namespace with")
    tag = os.getpid() % 10_000
    namespace, here, there = f"exo-remote-{tag}", f"exoh{tag}", f"exor{tag}"
    subnet = ipaddress.IPv4Network(f"10.213.{tag % 250}.{4 * (tag // 250 % 60)}/30")
    host_address, remote_address = (str(a) for a in subnet.hosts())
    steps = [(("netns", "add", namespace), None),
             (("link", "add", here, "type", "veth", "peer", "name", there, "netns",
               namespace), None),
             (("addr", "add", f"{host_address}/30", "dev", here), None),
             (("link", "set", here, "up"), None),
             (("addr", "add", f"{remote_address}/30", "dev", there), namespace),
             (("link", "set", there, "up"), namespace),
             (("link", "set", "lo", "up"), namespace)]
    _ip("link", "del", here)  # what a killed session with the same tag left behind
    _ip("netns", "del", namespace)
    try:
        for args, inside in steps:
            result = _ip(*args, namespace=inside)
            if result.returncode != 0:
                pytest.skip(f"cannot make the network namespace: ip {' '.join(args)}: "
                            f"{result.stderr.strip()}")
        yield namespace, host_address
    finally:
        _ip("link", "del", here)
        _ip("netns", "del", namespace)


def _intruder_env(domain: int, peer: str) -> dict:
    """Default discovery on the run's domain, static peers aimed at this host; none of the
    run's own settings (its profile, its discovery range)."""
    env = {key: value for key, value in os.environ.items()
           if not key.startswith(("FASTRTPS_", "FASTDDS_", "ROS_"))}
    return dict(env, ROS_DOMAIN_ID=str(domain), ROS_STATIC_PEERS=peer,
                RMW_IMPLEMENTATION="rmw_fastrtps_cpp", PYTHONPATH=os.pathsep.join(sys.path))


@pytest.mark.ros
@pytest.mark.slow
def test_an_intruder_on_another_host_gets_nothing_and_one_on_this_host_sees_the_run(
        remote_host, tmp_path):
    namespace, host_address = remote_host
    lease = lease_domain()
    domain = lease.domain_id
    lease.release()  # exo run takes it from the environment and holds it
    run = start_exo_run(tmp_path, "--mode", "realtime",
                        env=dict(os.environ, ROS_DOMAIN_ID=str(domain)))
    try:
        env = _intruder_env(domain, host_address)
        intruder = [sys.executable, str(INTRUDER), str(INTRUDER_SECONDS)]
        # another host has its own shared memory too: a private /dev/shm
        remote = subprocess.Popen(
            ["ip", "netns", "exec", namespace, "unshare", "--mount", "sh", "-c",
             'mount -t tmpfs exo-remote /dev/shm && exec "$@"', "sh", *intruder],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        local = subprocess.Popen(intruder, env=env, stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True)
        outputs = [process.communicate(timeout=60) for process in (remote, local)]
        for process, (_out, err) in zip((remote, local), outputs, strict=True):
            assert process.returncode == 0, err
        remote_saw, local_saw = (json.loads(out) for out, _err in outputs)
    finally:
        run.send_signal(signal.SIGINT)
        run.communicate(timeout=60)
    assert remote_saw == {"joint_states": 0, "command_readers": 0, "writers": 0, "nodes": []}
    # the positive control, with the same settings on this host
    assert local_saw["joint_states"] > 100 and local_saw["command_readers"] >= 1
    assert {"exo_plant", "exo_controller"} <= set(local_saw["nodes"])


@pytest.mark.ros
def test_a_profile_that_listens_beyond_this_host_is_refused_in_one_line(tmp_path):
    profile = tmp_path / "open.xml"
    profile.write_text('<?xml version="1.0" encoding="UTF-8" ?>\n<profiles xmlns='
                       '"http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">\n'
                       '  <participant profile_name="open" is_default_profile="true">'
                       "<rtps/></participant>\n</profiles>\n")
    # a process of its own: Fast DDS keeps the first profile it reads for the process
    result = subprocess.run([sys.executable, "-m", "exo_cli", "run", "--scenario",
                             "paper_nominal", "--duration", "1", "--out", str(tmp_path / "out"),
                             "--fastdds-profile", str(profile)], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 2, result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith(f"exo: error: the Fast DDS profile {profile} opens interfaces "
                           "beyond this host: ")
    assert "0.0.0.0" in line and "Traceback" not in result.stderr


@pytest.mark.ros
@pytest.mark.parametrize("localhost_only", [None, "1"])
def test_a_run_says_it_listens_on_this_host_only(tmp_path, localhost_only):
    # ROS_LOCALHOST_ONLY=1 in the user's shell: rcl would open UDP on every interface
    env = {} if localhost_only is None else {"ROS_LOCALHOST_ONLY": localhost_only}
    result = exo("run", "--scenario", "paper_nominal", "--duration", "0.2", "--out",
                 str(tmp_path / "out"), env=env)
    assert result.returncode == 0, result.stderr
    assert "network: host only: " in result.stdout
    document = json.loads((tmp_path / "out" / "metrics.json").read_text())
    # "PROCESS udp ADDRESS:PORT": the nodes' and this process's DDS sockets, host only
    addresses = {e.split()[2].rsplit(":", 1)[0] for e in document["network"]["endpoints"]}
    assert addresses == {"127.0.0.1", "239.255.0.1"}, document["network"]["endpoints"]
