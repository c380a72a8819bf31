"""The package installed from its wheel (not editable), run from a folder outside the checkout.

Each environment is a fresh venv holding the wheel, with this venv's dependencies linked
in (no index is reached) but not its editable install, so the installed copy is what runs.
"""
import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from exo_sim.offline import run_offline
from exo_sim.scenario import list_scenarios, load_scenario

pytestmark = pytest.mark.e2e  # each test installs the wheel into a fresh venv

CHECKOUT = Path(__file__).resolve().parents[1]
OURS = Path(sysconfig.get_paths()["purelib"])  # this venv's site-packages


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    """The project's wheel, built from a copy of the checkout (a build writes beside its
    sources)."""
    import shutil

    root = tmp_path_factory.mktemp("wheel")
    source = root / "source"
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(CHECKOUT / name, source / name)
    for name in ("src", "config"):
        shutil.copytree(CHECKOUT / name, source / name,
                        ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps",
                    "--no-build-isolation", "--no-index", "--wheel-dir", str(root),
                    str(source)], check=True, timeout=120)
    (built,) = root.glob("*.whl")
    return built


def _install(root: Path, wheel: Path) -> Path:
    """A fresh venv at ``root`` with the wheel installed and this venv's dependencies linked
    in: its site-packages (but not the editable install of the checkout), and the shared
    libraries and share/ the ROS 2 wheels put under the prefix."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(root)], check=True,
                   timeout=60)
    site = root / OURS.relative_to(sys.prefix)
    for entry in OURS.iterdir():
        if not entry.name.startswith(("__editable__", "exo_adrc-")):
            (site / entry.name).symlink_to(entry)
    for entry in (Path(sys.prefix) / "lib").iterdir():
        if entry.name != site.parent.name:
            (root / "lib" / entry.name).symlink_to(entry)
    (root / "share").symlink_to(Path(sys.prefix) / "share")
    subprocess.run([str(root / "bin" / "python"), "-m", "pip", "install", "--quiet",
                    "--no-deps", "--no-index", str(wheel)], check=True, timeout=120)
    return root


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory):
    return _install(tmp_path_factory.mktemp("installed") / "venv", wheel)


def _environment() -> dict:
    """This environment less what points at this venv or the checkout: the installed
    environment's ROS 2 wheels set up their own library path when it starts."""
    env = dict(os.environ)
    for name in ("_ROS_WHEELS_BOOTSTRAP_COMPLETE", "LD_LIBRARY_PATH", "PYTHONPATH",
                 "EXO_CONFIG_DIR"):
        env.pop(name, None)
    return env


def _exo(root: Path, cwd: Path, *args, timeout=120):
    return subprocess.run([str(root / "bin" / "exo"), *args], cwd=cwd, env=_environment(),
                          capture_output=True, text=True, timeout=timeout)


def test_the_installed_copy_is_what_runs(installed, tmp_path):
    modules = ("exo_cli", "exo_config", "exo_sim.scenario", "exo_plant.node",
               "exo_controller.node")
    code = "import importlib\n" + "".join(
        f"print(importlib.import_module({name!r}).__file__)\n" for name in modules)
    result = subprocess.run([str(installed / "bin" / "python"), "-c", code], cwd=tmp_path,
                            env=_environment(), capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    files = [Path(line) for line in result.stdout.splitlines()]
    assert len(files) == len(modules)
    for path in files:
        assert path.is_relative_to(installed) and not path.is_relative_to(CHECKOUT), path


def test_exo_scenarios_from_another_folder(installed, tmp_path):
    result = _exo(installed, tmp_path, "scenarios")
    assert result.returncode == 0, result.stderr
    assert [line.split()[0] for line in result.stdout.splitlines()] == list_scenarios()


def test_exo_offline_from_another_folder(installed, tmp_path):
    result = _exo(installed, tmp_path, "offline", "--scenario", "paper_nominal",
                  "--controller", "sm_adrc", "--out", "D")
    assert result.returncode == 0, result.stderr
    document = json.loads((tmp_path / "D" / "metrics.json").read_text())
    assert document["joints"] == run_offline(load_scenario("paper_nominal"), "sm_adrc").joints


@pytest.mark.ros
def test_exo_run_from_another_folder(installed, tmp_path):
    result = _exo(installed, tmp_path, "run", "--scenario", "paper_nominal", "--duration",
                  "1", "--out", "R")
    assert result.returncode == 0, result.stderr
    document = json.loads((tmp_path / "R" / "metrics.json").read_text())
    offline = run_offline(load_scenario("paper_nominal"), "pd_adrc", duration=1.0)
    assert document["samples"] == offline.samples == 1000
    for joint in ("hip", "knee"):
        for index, value in offline.joints[joint].items():
            assert document["joints"][joint][index] == pytest.approx(value, rel=1e-9)


@pytest.mark.parametrize("package, data, command", [
    ("exo_config", "exo_defaults.yaml", ["scenarios"]),
    ("exo_config", "scenarios", ["offline", "--scenario", "paper_nominal"]),
    ("exo_bringup", "fastdds.xml", ["run", "--scenario", "paper_nominal"]),
])
def test_a_data_file_missing_from_the_installed_package_is_named_in_one_line(
        wheel, tmp_path, package, data, command):
    root = _install(tmp_path / "venv", wheel)
    missing = root / OURS.relative_to(sys.prefix) / package / data
    if missing.is_dir():
        shutil.rmtree(missing)
    else:
        missing.unlink()
    result = _exo(root, tmp_path, *command)
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == [
        f"exo: error: {missing}: missing from the installed package {package} "
        "(reinstall exo-adrc)"]
