"""One way to declare a tunable: a dataclass field carrying default, bounds, unit and meaning.

Every component keeps its own parameter dataclass; ``param_table`` maps the MAVLink PARAM names
(PX4's names where PX4 has the parameter, project-prefixed names otherwise) to fields, so the
parameter protocol, files and tests all read the same declaration.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any


class ParamError(ValueError):
    """A parameter name is unknown, or its value is of the wrong type or out of bounds."""


@dataclass(frozen=True)
class ParamSpec:
    name: str        # MAVLink PARAM name, at most 16 characters
    field_name: str  # attribute of the owning dataclass
    default: float
    min: float
    max: float
    unit: str
    meaning: str
    is_int: bool

    def check(self, value: float) -> float | int:
        """The value converted to the field's type, or ParamError if it is not acceptable."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamError(f"{self.name}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ParamError(f"{self.name}: value must be finite, got {value!r}")
        if self.is_int:
            if value != int(value):
                raise ParamError(f"{self.name}: expected an integer, got {value!r}")
            value = int(value)
        if not (self.min <= value <= self.max):
            raise ParamError(f"{self.name}: {value} outside [{self.min}, {self.max}] {self.unit}")
        return int(value) if self.is_int else float(value)


def param(name: str, default: float, lo: float, hi: float, unit: str, meaning: str,
          is_int: bool = False) -> Any:
    """A dataclass field declared as a tunable parameter."""
    if len(name) > 16:
        raise ValueError(f"MAVLink parameter names are at most 16 characters: {name}")
    if not (lo <= default <= hi):
        raise ValueError(f"{name}: default {default} outside [{lo}, {hi}]")
    return field(default=default, metadata={"param": (name, lo, hi, unit, meaning, is_int)})


def param_specs(cls_or_obj) -> list[ParamSpec]:
    """The ParamSpec of every parameter field of a dataclass (class or instance)."""
    specs = []
    for f in fields(cls_or_obj):
        meta = f.metadata.get("param")
        if meta is None:
            continue
        name, lo, hi, unit, meaning, is_int = meta
        specs.append(ParamSpec(name, f.name, f.default, lo, hi, unit, meaning, is_int))
    return specs


def param_table(cls_or_obj) -> dict[str, ParamSpec]:
    """MAVLink name → ParamSpec for one parameter dataclass."""
    return {s.name: s for s in param_specs(cls_or_obj)}


def with_param(obj, name: str, value: float):
    """A copy of a frozen parameter dataclass with one MAVLink-named parameter changed."""
    table = param_table(obj)
    if name not in table:
        raise ParamError(f"unknown parameter {name}")
    spec = table[name]
    return replace(obj, **{spec.field_name: spec.check(value)})


def from_mapping(cls, values: dict[str, float]):
    """An instance of a parameter dataclass from MAVLink-named values; unknown names are errors."""
    table = param_table(cls)
    unknown = sorted(set(values) - set(table))
    if unknown:
        raise ParamError(f"unknown parameter(s) {', '.join(unknown)}")
    return cls(**{table[k].field_name: table[k].check(v) for k, v in values.items()})


class ParamStore:
    """Live values of several components' parameter dataclasses, settable by MAVLink name.

    Each component's current (frozen) dataclass is an attribute named by its key, so the code
    that uses a component reads ``store.<key>.<field>`` and always sees the latest value.
    """

    def __init__(self, components: dict[str, type]):
        self._owner: dict[str, tuple[str, ParamSpec]] = {}
        for key, cls in components.items():
            setattr(self, key, cls())
            for name, spec in param_table(cls).items():
                if name in self._owner:
                    raise ValueError(f"parameter {name} declared twice")
                self._owner[name] = (key, spec)
        self.names = sorted(self._owner)
        self._index = {n: i for i, n in enumerate(self.names)}

    def __contains__(self, name: str) -> bool:
        return name in self._owner

    def index(self, name: str) -> int:
        return self._index[name]

    def spec(self, name: str) -> ParamSpec:
        if name not in self._owner:
            raise ParamError(f"unknown parameter {name}")
        return self._owner[name][1]

    def get(self, name: str) -> float:
        if name not in self._owner:
            raise ParamError(f"unknown parameter {name}")
        key, spec = self._owner[name]
        return getattr(getattr(self, key), spec.field_name)

    def set(self, name: str, value: float) -> float | int:
        """Apply a value; raises ParamError (and changes nothing) if it is unknown or invalid."""
        if name not in self._owner:
            raise ParamError(f"unknown parameter {name}")
        key, spec = self._owner[name]
        checked = spec.check(value)
        setattr(self, key, replace(getattr(self, key), **{spec.field_name: checked}))
        return checked

    def values(self) -> dict[str, float]:
        return {n: self.get(n) for n in self.names}
