"""`make colcon` on a fresh clone of HEAD: the project built as the ROS 2 package exo_adrc by
colcon from PyPI (this venv's colcon and Python; no ROS installation), and what it installs.

Uncommitted changes are not in the clone.
"""
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from catkin_pkg.package import parse_package

# make colcon starts each node's executable, which gets as far as rclpy.init
pytestmark = pytest.mark.ros

CHECKOUT = Path(__file__).resolve().parents[1]
PACKAGE = "exo_adrc"
SCRIPTS = ("exo", "exo_plant", "exo_trajectory", "exo_controller", "exo_metrics")
EXEC_DEPENDS = {"rclpy", "rmw_fastrtps_cpp", "builtin_interfaces", "std_msgs", "sensor_msgs",
                "trajectory_msgs", "diagnostic_msgs", "rosgraph_msgs", "rcl_interfaces",
                "std_srvs"}


def _clone(dest: Path) -> Path:
    subprocess.run(["git", "clone", "--quiet", str(CHECKOUT), str(dest)], check=True,
                   timeout=120)
    return dest


def _environment() -> dict:
    """This environment less what points at this venv's ROS set-up, the checkout, a
    workspace or an outer make."""
    env = dict(os.environ)
    for name in ("_ROS_WHEELS_BOOTSTRAP_COMPLETE", "LD_LIBRARY_PATH", "PYTHONPATH",
                 "EXO_CONFIG_DIR", "AMENT_PREFIX_PATH", "COLCON_PREFIX_PATH", "MAKEFLAGS",
                 "MAKELEVEL", "MFLAGS"):
        env.pop(name, None)
    return env


def _make_colcon(clone: Path) -> subprocess.CompletedProcess:
    """`make colcon` in the clone with this venv as its VENV. ``-o`` keeps make from setting
    the venv up again: the clone's requirement files are newer than the venv's stamp."""
    return subprocess.run(["make", "--no-print-directory", "-C", str(clone), "colcon",
                           f"VENV={sys.prefix}", "-o", f"{sys.prefix}/.installed"],
                          env=_environment(), capture_output=True, text=True, timeout=300)


def _colcon_build(workspace: Path, *args) -> subprocess.CompletedProcess:
    """``colcon build`` with its defaults in a workspace, as a user of ROS 2 runs it."""
    return subprocess.run([str(Path(sys.prefix) / "bin" / "colcon"), "build", *args],
                          cwd=workspace, env=_environment(), capture_output=True, text=True,
                          timeout=300)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    clone = _clone(tmp_path_factory.mktemp("colcon") / "clone")
    return clone, _make_colcon(clone)


def _prefix(clone: Path) -> Path:
    return clone / "build" / "colcon" / "install" / PACKAGE


def test_make_colcon_passes_its_checks(built):
    clone, result = built
    assert result.returncode == 0, result.stdout + result.stderr
    lines = result.stdout.splitlines()
    assert lines[-1] == "make colcon: all checks passed"
    for script in SCRIPTS:
        module = "exo_cli/main.py" if script == "exo" else f"{script}/node.py"
        assert (f"make colcon: ok: {script} loads lib/python3.11/site-packages/{module}"
                in lines)


def test_the_console_scripts_are_where_ros2_run_looks(built):
    clone, result = built
    assert result.returncode == 0, result.stdout + result.stderr
    for script in SCRIPTS:
        path = _prefix(clone) / "lib" / PACKAGE / script
        assert path.is_file() and os.access(path, os.X_OK), path
        assert path.read_text().startswith(f"#!{sys.prefix}/bin/python"), path
    assert not (_prefix(clone) / "bin").exists()


def test_the_ament_index_and_package_xml_are_installed(built):
    clone, result = built
    assert result.returncode == 0, result.stdout + result.stderr
    marker = _prefix(clone) / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE
    assert marker.is_file() and marker.read_bytes() == b""
    installed = _prefix(clone) / "share" / PACKAGE / "package.xml"
    assert installed.read_bytes() == (clone / "package.xml").read_bytes()


def test_package_xml_is_format_3_with_pyprojects_version():
    # catkin_pkg parses and validates it, as colcon-ros does
    package = parse_package(str(CHECKOUT / "package.xml"))
    version = tomllib.loads((CHECKOUT / "pyproject.toml").read_text())["project"]["version"]
    assert package.package_format == 3
    assert package.name == PACKAGE
    assert package.version == version
    assert package.get_build_type() == "ament_python"
    assert package.licenses == ["Apache-2.0"]
    assert {dependency.name for dependency in package.exec_depends} == EXEC_DEPENDS


def test_the_build_leaves_the_source_tree_as_it_was(built):
    clone, result = built
    assert result.returncode == 0, result.stdout + result.stderr
    status = subprocess.run(["git", "status", "--porcelain", "--ignored"], cwd=clone,
                            capture_output=True, text=True, check=True, timeout=60)
    assert status.stdout.splitlines() == ["!! build/"]


def test_a_build_that_puts_the_scripts_elsewhere_fails_naming_the_first(tmp_path):
    clone = _clone(tmp_path / "clone")
    (clone / "setup.cfg").unlink()  # setuptools' default: bin/, where ros2 run never looks
    result = _make_colcon(clone)
    assert result.returncode != 0
    script = _prefix(clone) / "lib" / PACKAGE / "exo"
    assert f"make colcon: {script}: missing or not executable" in result.stderr.splitlines()


def test_colcon_build_in_a_workspace_with_the_clone_in_src(tmp_path):
    _clone(tmp_path / "src" / "exo-adrc")
    result = _colcon_build(tmp_path)
    assert result.returncode == 0, result.stdout + result.stderr
    for script in SCRIPTS:
        path = tmp_path / "install" / PACKAGE / "lib" / PACKAGE / script
        assert path.is_file() and os.access(path, os.X_OK), path


def test_a_symlink_install_is_refused_in_one_line(tmp_path):
    _clone(tmp_path / "src" / "exo-adrc")
    result = _colcon_build(tmp_path, "--symlink-install")
    assert result.returncode != 0
    assert (f"{tmp_path}/build/{PACKAGE}/setup.py: no pyproject.toml beside it, which holds "
            "the metadata (colcon build --symlink-install is not supported: build without it)"
            ) in (result.stdout + result.stderr).splitlines()
