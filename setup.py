"""What colcon's ament_python build runs: the metadata are pyproject.toml's; this adds only
the files ament needs installed, the package's marker in the ament index and its
package.xml (``ros2 run`` and ``ros2 pkg`` find the package through them)."""
import sys
from pathlib import Path

from setuptools import Distribution, setup

PACKAGE = "exo_adrc"  # the ROS package of package.xml


class _Distribution(Distribution):
    """colcon-python-setup-py 0.2.9 reads the settings of its dry run (``setup.py --dry-run``,
    stopped after the configuration) back with ast.literal_eval, which fails on the
    SpecifierSet setuptools makes of requires-python (colcon/colcon-python-setup-py#56):
    that run gets its text. Builds keep setuptools' value, which the metadata mark static."""

    def parse_config_files(self, *args, **kwargs):
        super().parse_config_files(*args, **kwargs)
        if self.script_args == ["--dry-run"] and self.python_requires is not None:
            self.python_requires = self.metadata.python_requires = str(self.python_requires)


# colcon build --symlink-install runs a link to this file in its build folder, where
# pyproject.toml is not: setuptools would build a nameless package without scripts.
if not Path(__file__).with_name("pyproject.toml").is_file():
    sys.exit(f"{__file__}: no pyproject.toml beside it, which holds the metadata (colcon "
             "build --symlink-install is not supported: build without it)")

setup(distclass=_Distribution, data_files=[
    ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
    (f"share/{PACKAGE}", ["package.xml"]),
])
