"""Parameter schemas shared by the offline engine and the ROS 2 nodes.

Each package describes its parameters once, as a tuple of :class:`ParamSpec`.
The offline engine validates scenario files against them, and the nodes turn
them into ``ParameterDescriptor`` declarations, so both refuse the same values
with the same message (modelled on generate_parameter_library's wording).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

from .errors import ExoError


class ParameterError(ExoError, ValueError):
    """A parameter value is missing, of the wrong type or outside its range."""

    def __init__(self, name: str, reason: str):
        super().__init__(f"{name}: {reason}")
        self.name = name
        self.reason = reason


_TYPE_NAMES = {
    "double": "a number",
    "int": "an integer",
    "bool": "a boolean",
    "string": "a string",
    "double_array": "a list of numbers",
}


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: its type, default and allowed values.

    ``type`` is one of ``double``, ``int``, ``bool``, ``string``,
    ``double_array``. ``low``/``high`` bound numbers (and every element of a
    ``double_array``); ``low_open`` makes the lower bound exclusive (x > low).
    ``choices`` restricts strings, and so does ``pattern`` (a regular expression the
    whole string must match), except the ``excluded`` strings. ``length`` fixes an
    array's size.
    ``read_only`` marks structure that cannot change once a node runs.
    """

    name: str
    type: str
    default: object
    description: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    choices: tuple[str, ...] = ()
    length: int | None = None
    read_only: bool = False
    pattern: str = ""
    excluded: tuple[str, ...] = ()

    def allowed(self) -> str:
        """The allowed values in words, for error messages and descriptors."""
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.pattern:
            other = (", other than " + ", ".join(self.excluded)) if self.excluded else ""
            return f"a string matching {self.pattern}{other}"
        parts = []
        if self.low is not None:
            parts.append(f"{'>' if self.low_open else '>='} {self.low:g}")
        if self.high is not None:
            parts.append(f"<= {self.high:g}")
        bounds = " and ".join(parts) if parts else "finite"
        if self.type == "double_array":
            size = f"{self.length} " if self.length else ""
            return f"a list of {size}numbers, each {bounds}"
        if self.type in ("double", "int"):
            return f"{_TYPE_NAMES[self.type]} {bounds}"
        return _TYPE_NAMES[self.type]

    def validate(self, value: object, strict: bool = False) -> object:
        """Return ``value`` in canonical form, or raise :class:`ParameterError`.

        ``strict`` applies ROS 2's typing of parameter files: a ``double`` must
        be written with a decimal point (YAML ``2`` is an integer, which a
        double parameter refuses), and so must every element of a list.
        """
        got = f"got {value!r}"
        if strict and self.type in ("double", "double_array"):
            items = value if isinstance(value, (list, tuple)) else [value]
            integers = [v for v in items if isinstance(v, int) and not isinstance(v, bool)]
            if integers:
                raise ParameterError(self.name, f"expected {self.allowed()}, written with "
                                     f"a decimal point (ROS 2 reads {integers[0]!r} as an "
                                     "integer), " + got)
        if self.type == "bool":
            if not isinstance(value, bool):
                raise ParameterError(self.name, f"expected {self.allowed()}, {got}")
            return value
        if self.type == "string":
            if not isinstance(value, str) or (self.choices and value not in self.choices) \
                    or (self.pattern and not re.fullmatch(self.pattern, value)) \
                    or value in self.excluded:
                raise ParameterError(self.name, f"expected {self.allowed()}, {got}")
            return value
        if self.type == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                raise ParameterError(self.name, f"expected {self.allowed()}, {got}")
            self._check_bounds(float(value), got)
            return value
        if self.type == "double":
            return self._number(value, got)
        if self.type == "double_array":
            if not isinstance(value, (list, tuple)):
                raise ParameterError(self.name, f"expected {self.allowed()}, {got}")
            if self.length is not None and len(value) != self.length:
                raise ParameterError(self.name, f"expected {self.allowed()}, {got}")
            return [self._number(v, got) for v in value]
        raise AssertionError(f"unknown parameter type {self.type!r}")

    def _number(self, value: object, got: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(self.name, f"expected {self.allowed()}, {got}")
        number = float(value)
        self._check_bounds(number, got)
        return number

    def _check_bounds(self, number: float, got: str) -> None:
        too_low = self.low is not None and (
            number <= self.low if self.low_open else number < self.low)
        too_high = self.high is not None and number > self.high
        if not math.isfinite(number) or too_low or too_high:
            raise ParameterError(self.name, f"expected {self.allowed()}, {got}")


def period_spec(description: str) -> ParamSpec:
    """Every node's ``dt``: 1 kHz by default; at least 10 us, so that a sample stamp in
    whole nanoseconds stays exact and a run's arrays stay a sane size."""
    return ParamSpec("dt", "double", 0.001, description, low=1e-5, high=0.1, read_only=True)


def default_of(specs: tuple[ParamSpec, ...], name: str) -> object:
    """The schema's default of parameter ``name``: what a keyword default in code must use."""
    for spec in specs:
        if spec.name == name:
            return spec.default
    raise KeyError(name)


def resolve(specs: tuple[ParamSpec, ...], values: dict[str, object],
            strict: bool = False) -> dict[str, object]:
    """Validate ``values`` against ``specs`` and fill in defaults.

    Unknown names are refused (a typo must not silently fall back to a
    default); the error lists the known names.
    """
    by_name = {spec.name: spec for spec in specs}
    unknown = sorted(set(values) - set(by_name))
    if unknown:
        raise ParameterError(
            unknown[0], "unknown parameter; known: " + ", ".join(sorted(by_name)))
    resolved = {}
    for spec in specs:
        raw = values.get(spec.name, spec.default)
        resolved[spec.name] = spec.validate(raw, strict and spec.name in values)
    return resolved


class ParamsConfig:
    """Base of a core's configuration, built from its parameter schema ``SPECS``.

    Subclasses set ``SPECS`` and build themselves from resolved values in
    :meth:`from_resolved`; the schema's checks and defaults apply to every way in."""

    SPECS: tuple[ParamSpec, ...] = ()

    @classmethod
    def from_params(cls, values: dict[str, object]):
        """From parameter values: validated, defaults filled in, unknown names refused."""
        return cls.from_resolved(resolve(cls.SPECS, values))

    @classmethod
    def from_node_parameters(cls, values: dict[str, object]):
        """From a node's resolved parameters, which hold names of the node's own beside the
        core's (the core would refuse them as unknown)."""
        names = {spec.name for spec in cls.SPECS}
        return cls.from_params({k: v for k, v in values.items() if k in names})

    @classmethod
    def from_resolved(cls, resolved: dict[str, object]):
        raise NotImplementedError(f"{cls.__name__} builds itself from resolved parameters")
