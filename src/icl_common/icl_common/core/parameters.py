"""Config dataclass fields that are documented ROS parameters, without rclpy.

Each process has one frozen config dataclass whose field defaults are its ROS parameters'
defaults. :func:`parameter` declares such a field with what a user needs to set it: a
description, bounds for numbers (``low``/``high`` inclusive, ``above`` a bound the value must
exceed), the allowed ``choices`` of a text and, for a parameter that may change while the node
runs, ``live``: when a change takes effect (e.g. ``"at the next /sim/reset"``). A parameter
without ``live`` is read-only: it is set at start (``-p``, ``--params-file``) and changing it
needs a restart.

The bounds are checked in one place, :func:`check_bounds`, which each config's ``__post_init__``
calls (``RewardConfig`` keeps its own check, which also refuses non-numbers and a plan's own
reward); ``icl_common.ros.nodes.declare_config`` shows the same bounds as the descriptor's range.
Choices are checked by the config itself (with its own message) and only described here.
A field that is itself a dataclass (``reward: RewardConfig``) is one parameter per nested field,
named ``reward.step_penalty``, ...; the nested fields are as live as the field that holds them.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Mapping, Sequence, TypeVar

ConfigT = TypeVar("ConfigT")

#: The key of a field's metadata that holds its :class:`ParameterInfo`.
METADATA_KEY = "icl_parameter"


@dataclass(frozen=True)
class ParameterInfo:
    """What a config field says about its ROS parameter (see the module docstring)."""

    description: str
    low: float | None = None
    high: float | None = None
    above: float | None = None
    choices: tuple[str, ...] = ()
    live: str | None = None

    def __post_init__(self) -> None:
        if not self.description.strip():
            raise ValueError("a parameter needs a description")
        if self.low is not None and self.above is not None:
            raise ValueError("a parameter has either low or above as its lower bound, not both")

    @property
    def read_only(self) -> bool:
        """True when a change needs a restart (the parameter says no ``live``)."""
        return self.live is None

    def constraints(self) -> str:
        """What the descriptor's range cannot say, in words: an exclusive bound, the choices, when a
        change takes effect."""
        parts = [f"> {self.above:g}"] if self.above is not None else []
        if self.choices:
            parts.append(f"one of: {', '.join(self.choices)}")
        if self.live is not None:
            parts.append(f"may be set while the node runs; takes effect {self.live}")
        return "; ".join(parts)

    def problem(self, name: str, value: Any) -> str | None:
        """Why ``value`` is outside this parameter's bounds, or None (NaN is outside any bound)."""
        if self.above is not None and not value > self.above:
            return f"{name} must be > {self.above:g}, got {value!r}"
        low, high = self.low, self.high
        if low is not None and high is not None and not low <= value <= high:
            return f"{name} must be in [{low:g}, {high:g}], got {value!r}"
        if low is not None and not value >= low:
            return f"{name} must be >= {low:g}, got {value!r}"
        if high is not None and not value <= high:
            return f"{name} must be <= {high:g}, got {value!r}"
        return None


def parameter(default: Any, description: str, *, low: float | None = None, high: float | None = None,
              above: float | None = None, choices: Sequence[str] = (), live: str | None = None) -> Any:
    """A dataclass field with ``default`` that is a ROS parameter (see the module docstring)."""
    info = ParameterInfo(description, low, high, above, tuple(choices), live)
    return dataclasses.field(default=default, metadata={METADATA_KEY: info})


def parameter_info(config_class: type, field: dataclasses.Field) -> ParameterInfo:
    """The :class:`ParameterInfo` of ``field``; a field without one is a TypeError naming it."""
    info = field.metadata.get(METADATA_KEY)
    if not isinstance(info, ParameterInfo):
        raise TypeError(f"{config_class.__name__}.{field.name} is not declared with parameter(): "
                        "every config field needs a description")
    return info


def check_bounds(config: Any, error: type[ValueError] = ValueError) -> None:
    """Raise ``error`` naming the first field of ``config`` outside its bounds (for ``__post_init__``)."""
    for field in dataclasses.fields(config):
        problem = parameter_info(type(config), field).problem(field.name, getattr(config, field.name))
        if problem is not None:
            raise error(problem)


@dataclass(frozen=True)
class ConfigParameter:
    """One ROS parameter of a config: its flat name, its value in the config, and its info."""

    name: str
    value: Any
    info: ParameterInfo


def config_parameters(config: Any, prefix: str = "", live: str | None = None) -> list[ConfigParameter]:
    """Every parameter of ``config`` (an instance), nested dataclasses flattened as ``prefix.name``."""
    parameters = []
    for field in dataclasses.fields(config):
        info = parameter_info(type(config), field)
        value = getattr(config, field.name)
        if prefix:  # a nested field is as live as the field that holds it
            info = dataclasses.replace(info, live=live)
        if dataclasses.is_dataclass(value):
            parameters.extend(config_parameters(value, f"{prefix}{field.name}.", info.live))
        else:
            parameters.append(ConfigParameter(prefix + field.name, value, info))
    return parameters


def replaced(config: ConfigT, changes: Mapping[str, Any]) -> ConfigT:
    """A copy of ``config`` with ``changes`` (flat names: ``reward.scaling`` changes the nested
    field), validated by each dataclass's own ``__post_init__``; an unknown name is a ValueError."""
    known = {field.name for field in dataclasses.fields(config)}
    unknown = sorted(name for name in changes if name.partition(".")[0] not in known or (
        "." in name and not dataclasses.is_dataclass(getattr(config, name.partition(".")[0]))))
    if unknown:
        raise ValueError(f"unknown config keys {unknown}")
    direct: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for name, value in changes.items():
        head, dot, rest = name.partition(".")
        if dot:
            nested.setdefault(head, {})[rest] = value
        else:
            direct[name] = value
    for head, inner in nested.items():
        direct[head] = replaced(direct.get(head, getattr(config, head)), inner)
    return dataclasses.replace(config, **direct)
