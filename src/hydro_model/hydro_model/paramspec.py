"""Declared parameters: name, type, unit, allowed range and meaning, and their validation.

Every node declares the parameters it reads as :class:`ParamSpec` objects; a parameter file
is checked against those declarations before anything starts.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["ParamError", "ParamSpec", "fields_from", "validate_values"]


class ParamError(ValueError):
    """A parameter file or value is wrong; the message names file, key and allowed range."""


@dataclass(frozen=True)
class ParamSpec:
    """One declared parameter.

    ``kind`` is one of ``float``, ``int``, ``bool``, ``str``, ``float_list``, ``str_list``.
    ``lo``/``hi`` bound numbers (inclusive); ``choices`` bound strings. ``tunable``: the
    node takes a new value while it runs (``ros2 param set``); every other parameter is
    read-only once the node has started.
    """

    name: str
    kind: str
    unit: str
    doc: str
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] = ()
    default: Any = None
    tunable: bool = False

    def described(self) -> str:
        """Its meaning with the unit, and whether it is tunable (ROS parameter descriptors)."""
        unit = f" [{self.unit}]" if self.unit else ""
        return f"{self.doc}{unit}{' (tunable while running)' if self.tunable else ''}"

    def allowed(self) -> str:
        """Human-readable allowed range, for error messages and help text."""
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.kind in ("float", "int", "float_list"):
            lo = "-inf" if self.lo is None else f"{self.lo:g}"
            hi = "+inf" if self.hi is None else f"{self.hi:g}"
            what = "list of numbers each" if self.kind == "float_list" else self.kind
            return f"{what} in [{lo}, {hi}] {self.unit}".rstrip()
        return self.kind

    def check(self, value: Any, where: str) -> Any:
        """Return the value converted to its kind, or raise :class:`ParamError`."""
        prefix = f"{where}: parameter '{self.name}'"
        if self.kind == "bool":
            if not isinstance(value, bool):
                raise ParamError(f"{prefix} must be true or false, got {value!r}")
            return value
        if self.kind == "str":
            if not isinstance(value, str):
                raise ParamError(f"{prefix} must be a string ({self.allowed()}), got {value!r}")
            if self.choices and value not in self.choices:
                raise ParamError(f"{prefix} = {value!r} is not allowed; {self.allowed()}")
            return value
        if self.kind == "float_list":
            if not isinstance(value, list | tuple) or not value:
                raise ParamError(f"{prefix} must be a non-empty list, got {value!r}")
            return [self._number(v, prefix, float) for v in value]
        if self.kind == "str_list":
            if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
                raise ParamError(f"{prefix} must be a list of strings, got {value!r}")
            return list(value)
        if self.kind == "int":
            return self._number(value, prefix, int)
        return self._number(value, prefix, float)

    def _number(self, value: Any, prefix: str, typ: type) -> Any:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParamError(
                f"{prefix} must be a number ({self.allowed()}), got {type(value).__name__} "
                f"{value!r}"
            )
        if typ is int and not float(value).is_integer():
            raise ParamError(f"{prefix} must be a whole number ({self.allowed()}), got {value!r}")
        x = typ(value)
        if isinstance(x, float) and not math.isfinite(x):
            raise ParamError(f"{prefix} must be finite ({self.allowed()}), got {value!r}")
        if (self.lo is not None and x < self.lo) or (self.hi is not None and x > self.hi):
            raise ParamError(f"{prefix} = {value!r} is out of range; allowed: {self.allowed()}")
        return x


def validate_values(
    values: Mapping[str, Any], specs: Iterable[ParamSpec], where: str
) -> dict[str, Any]:
    """Check ``values`` against ``specs``: unknown, missing, type and range errors all raise.

    A spec with a non-``None`` default may be left out.
    """
    by_name = {s.name: s for s in specs}
    unknown = sorted(set(values) - set(by_name))
    if unknown:
        raise ParamError(
            f"{where}: unknown parameter(s) {', '.join(unknown)}; "
            f"known: {', '.join(sorted(by_name))}"
        )
    out: dict[str, Any] = {}
    for name, spec in by_name.items():
        if name in values:
            out[name] = spec.check(values[name], where)
        elif spec.default is not None:
            out[name] = spec.default
        else:
            raise ParamError(f"{where}: missing parameter '{name}' ({spec.doc}; {spec.allowed()})")
    return out


def fields_from(cls: type[Any], values: Mapping[str, Any]) -> dict[str, Any]:
    """The entries of ``values`` that are fields of the dataclass ``cls`` (extras ignored)."""
    import dataclasses

    return {f.name: values[f.name] for f in dataclasses.fields(cls)}
