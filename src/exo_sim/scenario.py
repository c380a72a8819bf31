"""Scenarios: ROS 2 parameter files in config/, loaded and validated.

A scenario ``S`` is ``config/exo_defaults.yaml`` followed by
``config/scenarios/S.yaml`` and then the user's parameter files (``--params-file``);
later files override earlier ones, key by key, as
``--ros-args --params-file a.yaml --params-file b.yaml`` does, and every file is
validated the same way. Each file is a standard ROS 2 parameter file::

    exo_controller:            # node name (or /** for every node)
      ros__parameters:
        pd: {kp: [600.0, 600.0]}   # nested keys become pd.kp

A scenario file's first comment line ``# description: ...`` is what
``exo scenarios`` shows.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import yaml

from exo_common.data import config_dir
from exo_common.errors import UsageError
from exo_common.params import ParameterError, resolve
from exo_controller.adrc import ControllerConfig
from exo_controller.params import CONTROLLER_NODE_PARAM_SPECS
from exo_metrics.params import METRICS_PARAM_SPECS
from exo_plant.params import PLANT_NODE_PARAM_SPECS
from exo_plant.simulator import PlantConfig
from exo_trajectory.params import (
    TRAJECTORY_NODE_PARAM_SPECS,
    TrajectoryConfig,
    limits_from_params,
)

NODE_SPECS = {
    "exo_plant": PLANT_NODE_PARAM_SPECS,
    "exo_trajectory": TRAJECTORY_NODE_PARAM_SPECS,
    "exo_controller": CONTROLLER_NODE_PARAM_SPECS,
    "exo_metrics": METRICS_PARAM_SPECS,
}
WILDCARD = "/**"
# Parameters every rclpy node declares itself.
ROS_BUILTIN_PARAMS = ("use_sim_time",)
# Set by `exo run` for each run (its generated parameter file): a parameter file's value
# would be silently overridden, so it is refused with what sets it instead.
SET_BY_EXO_RUN = {
    ("exo_plant", "mode"): "--mode",
    ("exo_plant", "duration"): "exo_trajectory.duration or --duration",
    ("exo_plant", "lockstep.hold_at"): "--switch",
    ("exo_controller", "publish_observer"): "--bag and --foxglove",
    # false for every node (exo_bringup.orchestrator: no node reads its clock)
    **{(node, "use_sim_time"): "exo run (always false)" for node in NODE_SPECS},
}
DEFAULTS_FILE = "exo_defaults.yaml"


class _UniqueKeyLoader(yaml.SafeLoader):
    """A YAML loader that reads a parameter file as ROS 2 does, or refuses it: a key given
    twice in one mapping (PyYAML keeps the last), anchors and aliases (rcl refuses them)
    and explicit tags such as ``!!float 1`` (rcl reads the value, not the tag)."""

    def compose_node(self, parent, index):
        event = self.peek_event()
        if isinstance(event, yaml.AliasEvent) or getattr(event, "anchor", None):
            raise yaml.composer.ComposerError(
                None, None, "anchors and aliases are not read by ROS 2", event.start_mark)
        if getattr(event, "tag", None) not in (None, "!"):
            raise yaml.composer.ComposerError(
                None, None, f"explicit tag {event.tag} is not read by ROS 2", event.start_mark)
        return super().compose_node(parent, index)


def _unique_mapping(loader, node, deep=False):
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark)
        seen.add(key)
    return yaml.SafeLoader.construct_mapping(loader, node, deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _unique_mapping)
# ROS 2's parameter parser reads 1e-6 and 2E3 as doubles; PyYAML's YAML 1.1 rules read
# them as strings (its floats need a dot and a signed exponent). Integers still match
# PyYAML's own rule first.
_UniqueKeyLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][-+]?[0-9]+)?$"),
    list("-+0123456789."))


class ScenarioError(UsageError):
    """A scenario is unknown or one of its files is malformed; one line, names file and key."""


def scenario_files(name: str, directory: Path | None = None) -> list[Path]:
    directory = directory or config_dir()
    path = directory / "scenarios" / f"{name}.yaml"
    if not path.is_file():
        known = ", ".join(list_scenarios(directory)) or "none"
        raise ScenarioError(f"unknown scenario {name!r} (no {path}); known: {known}")
    return [directory / DEFAULTS_FILE, path]


def list_scenarios(directory: Path | None = None) -> list[str]:
    directory = directory or config_dir()
    return sorted(p.stem for p in (directory / "scenarios").glob("*.yaml"))


def describe(name: str, directory: Path | None = None) -> str:
    """The ``# description:`` line of a scenario file, or ''."""
    path = (directory or config_dir()) / "scenarios" / f"{name}.yaml"
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        if line.startswith("# description:"):
            return line.removeprefix("# description:").strip()
    return ""


def _flatten(prefix: str, tree: dict, out: dict, path: Path) -> None:
    for key, value in tree.items():
        if not isinstance(key, str):
            raise ScenarioError(f"{path}: {prefix}{key!r}: parameter names must be strings")
        name = prefix + key
        if isinstance(value, dict):
            _flatten(name + ".", value, out, path)
        else:
            out[name] = value


def read_parameter_file(path: Path) -> dict[str, dict[str, object]]:
    """{node: {dotted.name: value}} from one ROS 2 parameter file."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ScenarioError(f"{path}: cannot read: {err.strerror}") from None
    except UnicodeDecodeError as err:
        raise ScenarioError(f"{path}: not UTF-8 text (byte {err.start})") from None
    try:
        tree = yaml.load(text, Loader=_UniqueKeyLoader)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise ScenarioError(f"{path}: {where}malformed YAML: {problem}") from None
    if tree is None:
        return {}
    if not isinstance(tree, dict):
        raise ScenarioError(f"{path}: expected a mapping of node names at the top level")
    nodes = {}
    for node, body in tree.items():
        node_name = node if node == WILDCARD else str(node).lstrip("/")
        if node_name != WILDCARD and node_name not in NODE_SPECS:
            raise ScenarioError(f"{path}: {node}: unknown node; known: "
                                + ", ".join([WILDCARD, *NODE_SPECS]))
        if not isinstance(body, dict) or set(body) != {"ros__parameters"} \
                or not isinstance(body["ros__parameters"], dict):
            raise ScenarioError(f"{path}: {node}: expected exactly one key, "
                                "'ros__parameters', holding a mapping")
        # `exo_plant` and `/exo_plant` name one node: their sections merge, as in rcl
        _flatten("", body["ros__parameters"], nodes.setdefault(node_name, {}), path)
    return nodes


def layer_parameter_files(files) -> tuple[dict, dict]:
    """The parameter files layered in order, as ``--ros-args --params-file`` does:
    ({node: {dotted.name: value}}, {(node, name): the file it came from}).

    A key no node has, or one that ``exo run`` sets for each run, is refused
    (ScenarioError naming the file and the key); values are validated later, by
    the nodes' schemas."""
    merged: dict[str, dict[str, object]] = {n: {} for n in NODE_SPECS}
    origin: dict[tuple[str, str], str] = {}
    for path in files:
        for node, params in read_parameter_file(path).items():
            targets = list(NODE_SPECS) if node == WILDCARD else [node]
            for key, value in params.items():
                takers = [t for t in targets if key in {s.name for s in NODE_SPECS[t]}
                          or key in ROS_BUILTIN_PARAMS]
                if not takers:
                    where = "any node" if node == WILDCARD else node
                    raise ScenarioError(f"{path}: {node}.{key}: not a parameter of {where}")
                for target in takers:
                    if (target, key) in SET_BY_EXO_RUN:
                        raise ScenarioError(f"{path}: {target}.{key}: set for each run by "
                                            f"{SET_BY_EXO_RUN[(target, key)]}, not by a "
                                            "parameter file")
                    merged[target][key] = value
                    origin[(target, key)] = str(path)
    return merged, origin


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: per-node parameters and the cores' configurations."""

    name: str
    # the parameter files layered in order: the defaults, the scenario's, then the
    # --params-file ones; a graph run gives every node these, in this order
    files: tuple[Path, ...]
    parameters: dict[str, dict[str, object]]   # node -> resolved parameters
    plant: PlantConfig
    trajectory: TrajectoryConfig
    controller: ControllerConfig
    metrics: dict[str, object]
    # node -> {name: value} given to load_scenario on top of the files: a graph run
    # passes them to the nodes in its generated parameter file
    overrides: dict[str, dict[str, object]]


def load_scenario(name: str, overrides: dict[str, dict[str, object]] | None = None,
                  directory: Path | None = None, params_files: tuple[Path, ...] = ()
                  ) -> Scenario:
    """Read, merge and validate scenario ``name``, then ``params_files`` on top (the
    ``--params-file`` ones, validated as the scenario's own); ``overrides`` win over
    every file."""
    files = [*scenario_files(name, directory), *(Path(path) for path in params_files)]
    merged, origin = layer_parameter_files(files)
    for node, params in (overrides or {}).items():
        for key, value in params.items():
            merged[node][key] = value
            origin[(node, key)] = "command line"
    resolved = {}
    for node, specs in NODE_SPECS.items():
        values = {k: v for k, v in merged[node].items() if k not in ROS_BUILTIN_PARAMS}
        try:
            resolved[node] = resolve(specs, values, strict=True)
        except ParameterError as err:
            source = origin.get((node, err.name), str(files[-1]))
            raise ScenarioError(f"{source}: {node}.{err.name}: {err.reason}") from None
    configs = {}
    for node, factory in (("exo_plant", PlantConfig), ("exo_trajectory", TrajectoryConfig),
                          ("exo_controller", ControllerConfig)):
        try:
            configs[node] = factory.from_node_parameters(resolved[node])
            if node == "exo_controller":  # its safety monitor's limits
                limits_from_params(resolved[node])
        except ParameterError as err:
            source = origin.get((node, err.name), str(files[-1]))
            raise ScenarioError(f"{source}: {node}.{err.name}: {err.reason}") from None
    plant, trajectory, controller = configs.values()
    for node in ("exo_trajectory", "exo_controller", "exo_metrics"):
        if resolved[node]["dt"] != plant.dt:
            source = origin.get((node, "dt"), str(files[-1]))
            raise ScenarioError(f"{source}: {node}.dt: expected the plant's dt "
                                f"({plant.dt!r}), got {resolved[node]['dt']!r}")
    _check_across_nodes(resolved, origin, files)
    return Scenario(name, tuple(files), resolved, plant, trajectory, controller,
                    resolved["exo_metrics"],
                    {node: dict(params) for node, params in (overrides or {}).items()})


def _check_across_nodes(resolved: dict, origin: dict, files: list[Path]) -> None:
    """Values each valid alone that do not work together."""
    def where(node, key):
        return origin.get((node, key), str(files[-1]))

    layers = {str(path): i for i, path in enumerate(files)}  # the command line comes last

    def layer(node, key):
        return layers.get(where(node, key), len(files))

    plant, trajectory = resolved["exo_plant"], resolved["exo_trajectory"]
    # else the plant listens where no torque comes (the topic matters in forward_effort only)
    keys = ["command_interface"]
    if plant["command_interface"] == "forward_effort":
        keys.append("forward_effort.topic")
    for key in keys:
        if resolved["exo_controller"][key] != plant[key]:
            # the value given last broke the pair: it is the one named
            other, named = sorted(("exo_controller", "exo_plant"), key=lambda n: layer(n, key))
            raise ScenarioError(
                f"{where(named, key)}: {named}.{key}: expected {other}'s {key} "
                f"({resolved[other][key]!r}; set both, or in /**), "
                f"got {resolved[named][key]!r}")
    if trajectory["lookahead"] <= plant["clock_period"]:
        raise ScenarioError(
            f"{where('exo_trajectory', 'lookahead')}: exo_trajectory.lookahead: expected more "
            f"than exo_plant.clock_period ({plant['clock_period']!r} s): the reference is "
            f"paced by /clock, got {trajectory['lookahead']!r}")
