"""Files shipped as package data: the parameter files, the Fast DDS profile, the paper's tables.

They are found through :mod:`importlib.resources`, so an installed package (not only
a checkout) finds them; ``EXO_CONFIG_DIR`` points the parameter files elsewhere.
"""
from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

from .errors import MissingDataFile

CONFIG_DIR_ENV = "EXO_CONFIG_DIR"


def package_file(package: str, relative: str) -> Path:
    """The path of ``relative`` inside ``package``'s data; MissingDataFile names it if absent."""
    path = Path(str(resources.files(package).joinpath(relative)))
    if not path.exists():
        raise MissingDataFile(f"{path}: missing from the installed package {package} "
                              "(reinstall exo-adrc)")
    return path


def config_dir() -> Path:
    """``$EXO_CONFIG_DIR``, else the shipped parameter files (config/ of the checkout)."""
    env = os.environ.get(CONFIG_DIR_ENV)
    if env:
        return Path(env)
    package_file("exo_config", "scenarios")  # an installation without them is incomplete
    return package_file("exo_config", "exo_defaults.yaml").parent
