"""ROS 2 parameter files and the one loader that resolves a node's parameters from them.

A params file maps node names to ``ros__parameters``; nested maps are flattened to dotted
names as ROS does, and the same file works with ``--ros-args --params-file`` on a ROS
machine. :class:`ParamStack` is the loader every path uses (the ``hydro`` CLI, the console
scripts on the DDS transport and under rclpy), with these rules:

1. Files apply in the order given; a later file wins over an earlier one, whole (its
   ``/**`` too: several ``--params-file``/``--params``, or a launch file's parameter dicts,
   layer as one expects).
2. Within one file: sections whose name is a pattern matching the node (``/**``,
   ``/**/name``, ``/rig/*``) first, then the node's extra sections (its ``PARAM_SECTIONS``,
   e.g. the rig emulator reads ``plant_sim``, and the section of its class's name, so a
   plant remapped to ``plant_b`` still reads ``plant_sim``), then the section of the
   node's own (remapped) name, ``name`` or ``/namespace/name``.
3. ``-p key:=value`` (or ``--set node.key=value``) last.

Pattern sections and extra sections give a node only the keys it declares; its own section
and ``-p`` must hold declared keys only. rcl itself merges several files differently (a
later file's ``/**`` loses to an earlier file's node section), which is why hydro nodes
resolve their parameters with this loader on every transport and declare the result.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import yaml

from hydro_model.paramspec import ParamError, ParamSpec, validate_values

__all__ = [
    "WILDCARD",
    "ParamStack",
    "ParamsFile",
    "is_pattern",
    "load_params_file",
    "node_fqn",
    "parse_value",
    "section_matches",
]

WILDCARD = "/**"


class _Loader(yaml.SafeLoader):
    """Safe YAML with YAML 1.2 floats: ``1e-3`` is a number, as for ROS 2's parser; a key
    twice in one map is an error (YAML drops the first silently)."""


def _unique_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode) -> Any:
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None,
                None,
                f"duplicate key {key!r} (first on line {seen[key]})",
                key_node.start_mark,
            )
        seen[key] = key_node.start_mark.line + 1
    return loader.construct_mapping(node)


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _unique_mapping)


def _yaml_error(path: Path, exc: yaml.YAMLError) -> ParamError:
    """``FILE:LINE:COLUMN: PROBLEM``, as a compiler names a place."""
    mark = getattr(exc, "problem_mark", None)
    where = f"{path}:{mark.line + 1}:{mark.column + 1}" if mark is not None else str(path)
    problem = getattr(exc, "problem", None) or str(exc)
    context = getattr(exc, "context", None)
    return ParamError(f"{where}: not valid YAML: {problem}" + (f" ({context})" if context else ""))


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)


def parse_value(text: str) -> Any:
    """Parse one YAML scalar or list the way the params files (and ``-p``) are parsed."""
    try:
        return yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        raise ParamError(f"cannot parse value {text!r}: {exc}") from exc


def _flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def node_fqn(name: str, namespace: str = "") -> str:
    """Fully qualified node name: ``("servo", "/rig") -> "/rig/servo"``."""
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return f"{ns}/{name.strip('/')}"


def is_pattern(section: str) -> bool:
    """A section name with ``*`` or ``**`` (matches by pattern, like ``/**``)."""
    return "*" in section


@cache
def _pattern(section: str) -> re.Pattern[str]:
    name = section if section.startswith("/") else "/" + section
    parts = []
    for token in name.split("/")[1:]:
        if token == "**":
            parts.append(r"(?:/[^/]+)*")
        else:
            parts.append("/" + re.escape(token).replace(r"\*", "[^/]*"))
    return re.compile("".join(parts) + "$")


def section_matches(section: str, fqn: str) -> bool:
    """Whether a params-file section applies to the node ``fqn`` (rcl's name matching:
    ``name`` equals ``/name``, ``*`` is one name token, ``/**`` any number of them)."""
    return bool(_pattern(section).match(fqn))


class ParamsFile:
    """A parsed parameter file: ``sections[section_name] -> {key: value}`` in file order."""

    def __init__(self, path: Path, sections: dict[str, dict[str, Any]]) -> None:
        self.path = path
        self.sections = sections


def load_params_file(path: str | Path) -> ParamsFile:
    """Parse a ROS 2 params file; malformed YAML or layout raises :class:`ParamError`."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ParamError(f"{path}: cannot read parameter file: {exc.strerror}") from exc
    try:
        data = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        raise _yaml_error(path, exc) from exc
    if not isinstance(data, Mapping):
        raise ParamError(f"{path}: expected a map of node names to 'ros__parameters'")
    sections: dict[str, dict[str, Any]] = {}
    for node, body in data.items():
        if not isinstance(body, Mapping) or "ros__parameters" not in body:
            raise ParamError(f"{path}: section '{node}' must contain 'ros__parameters'")
        params = body["ros__parameters"]
        if params is None:
            params = {}
        if not isinstance(params, Mapping):
            raise ParamError(f"{path}: '{node}.ros__parameters' must be a map")
        name = str(node)
        if not is_pattern(name):
            name = name.lstrip("/")
        sections[name] = _flatten(params)
    return ParamsFile(path, sections)


def _own_section(section: str, fqn: str) -> bool:
    return not is_pattern(section) and "/" + section.lstrip("/") == fqn


@dataclass
class ParamStack:
    """Parameter files in order, resolved per node with the rules in the module docstring."""

    files: list[ParamsFile] = field(default_factory=list)

    @classmethod
    def load(cls, paths: Iterable[str | Path]) -> ParamStack:
        """Parse every file (each error names its file)."""
        return cls([load_params_file(p) for p in paths])

    @property
    def where(self) -> str:
        """The files, for messages."""
        return ", ".join(str(f.path) for f in self.files) or "(no parameter file)"

    def for_node(
        self,
        fqn: str,
        specs: Sequence[ParamSpec],
        extra_sections: Sequence[str] = (),
        overrides: Mapping[str, Any] | None = None,
        override_origin: str = "-p",
    ) -> dict[str, Any]:
        """Validated parameters of the node ``fqn`` (``/name`` or ``/ns/name``).

        Unknown keys in the node's own section or in ``overrides`` raise
        :class:`ParamError` naming the file (or ``override_origin``), the node and the key.
        """
        if not fqn.startswith("/"):
            fqn = "/" + fqn
        declared = {s.name for s in specs}
        name = fqn.split("/")[-1]
        merged: dict[str, Any] = {}
        for pf in self.files:
            for section, values in pf.sections.items():
                if is_pattern(section) and section_matches(section, fqn):
                    merged.update({k: v for k, v in values.items() if k in declared})
            for extra in extra_sections:
                values = pf.sections.get(extra, {})
                merged.update({k: v for k, v in values.items() if k in declared})
            for section, values in pf.sections.items():
                if _own_section(section, fqn):
                    _reject_unknown(values, declared, f"{pf.path} [{section}]", name)
                    merged.update(values)
        if overrides:
            _reject_unknown(overrides, declared, override_origin, name)
            by_name = {s.name: s for s in specs}
            for key, value in overrides.items():  # errors name where the value came from
                by_name[key].check(value, override_origin)
            merged.update(overrides)
        return validate_values(merged, specs, f"{self.where} [{fqn}]")

    def check_sections(self, known: Mapping[str, Iterable[ParamSpec]], own: str = "") -> None:
        """Every plain section names a known node (or ``own``), every key of a pattern
        section is declared by some known node."""
        names = {s.name for specs in known.values() for s in specs}
        for pf in self.files:
            for section, values in pf.sections.items():
                if is_pattern(section):
                    unknown = sorted(set(values) - names)
                    if unknown:
                        raise ParamError(
                            f"{pf.path} [{section}]: unknown parameter(s) {', '.join(unknown)}"
                            " (no hydro node declares them)"
                        )
                    continue
                base = section.split("/")[-1]
                if base not in known and base != own.split("/")[-1]:
                    raise ParamError(
                        f"{pf.path}: unknown node section '{section}'; "
                        f"known: {', '.join(sorted(known))}"
                    )


def _reject_unknown(values: Mapping[str, Any], declared: set[str], where: str, node: str) -> None:
    unknown = sorted(set(values) - declared)
    if unknown:
        hints = []
        for key in unknown:
            close = sorted(d for d in declared if d.startswith(key)) or difflib.get_close_matches(
                key, declared, n=1
            )
            hints.append(f"'{key}'" + (f" (did you mean '{close[0]}'?)" if close else ""))
        raise ParamError(
            f"{where}: unknown parameter(s) {', '.join(hints)} of node '{node}' "
            f"(`{node} --help` lists its {len(declared)} parameters)"
        )
