"""Tripwire for ``make test-fast``: with EXO_ROS_TRIPWIRE=FILE set and this directory on
PYTHONPATH, any process (the test run or one it starts) that initialises a ROS context
appends a line to FILE naming itself and the test, and fails. Python imports
``sitecustomize`` at start-up, so this holds without a conftest and in every subprocess."""
import importlib.abc
import importlib.util
import json
import os
import sys

_FILE = os.environ.get("EXO_ROS_TRIPWIRE")


def _forbid(context_class) -> None:
    def init(self, *args, **kwargs):
        record = {"pid": os.getpid(), "argv": sys.argv,
                  "test": os.environ.get("PYTEST_CURRENT_TEST")}
        with open(_FILE, "a") as log:
            log.write(json.dumps(record) + "\n")
        raise RuntimeError("a ROS context was initialised in a run that forbids ROS "
                           "(mark the test with pytest.mark.ros)")

    context_class.init = init


class _ArmRclpyContext(importlib.abc.MetaPathFinder):
    """Finds rclpy.context as usual and replaces Context.init once the module has run."""

    def find_spec(self, name, path, target=None):
        if name != "rclpy.context":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is None:
            return None
        exec_module = spec.loader.exec_module

        def exec_and_forbid(module):
            exec_module(module)
            _forbid(module.Context)

        spec.loader.exec_module = exec_and_forbid
        return spec


if _FILE:
    sys.meta_path.insert(0, _ArmRclpyContext())
