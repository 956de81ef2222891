"""ROS 2 parameter files (``node: ros__parameters: ...``), loaded and validated without ROS.

The same file works with ``--ros-args --params-file`` on a ROS machine. Keys under the
wildcard section ``/**`` are shared by every node (the Table II facts live there once);
nested maps are flattened to dotted names as ROS does.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from hydro_model.paramspec import ParamError, ParamSpec, validate_values

__all__ = ["WILDCARD", "ParamsFile", "load_params_file", "parse_value"]

WILDCARD = "/**"


class _Loader(yaml.SafeLoader):
    """Safe YAML with YAML 1.2 floats: ``1e-3`` is a number, as for ROS 2's parser."""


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
    """Parse one YAML scalar or list the way the params files are parsed."""
    return yaml.load(text, Loader=_Loader)


def _flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


class ParamsFile:
    """A parsed parameter file: ``sections[node_name] -> {key: value}``."""

    def __init__(self, path: Path, sections: dict[str, dict[str, Any]]) -> None:
        self.path = path
        self.sections = sections

    def for_node(
        self,
        node: str,
        specs: Sequence[ParamSpec],
        overrides: Mapping[str, Any] | None = None,
        extra_sections: Sequence[str] = (),
    ) -> dict[str, Any]:
        """Validated parameters of ``node``: wildcard values, then ``extra_sections`` (only
        the keys ``node`` declares), then its own section, then overrides."""
        names = {s.name for s in specs}
        merged = {k: v for k, v in self.sections.get(WILDCARD, {}).items() if k in names}
        for extra in extra_sections:
            merged.update({k: v for k, v in self.sections.get(extra, {}).items() if k in names})
        merged.update(self.sections.get(node.lstrip("/"), {}))
        if overrides:
            merged.update(overrides)
        return validate_values(merged, specs, f"{self.path} [{node}]")

    def validate_all(
        self,
        node_specs: Mapping[str, Iterable[ParamSpec]],
        extra_sections: Mapping[str, Sequence[str]] | None = None,
    ) -> None:
        """Check every section: known node names only, every key declared somewhere."""
        all_names = {s.name for specs in node_specs.values() for s in specs}
        for section, values in self.sections.items():
            if section == WILDCARD:
                unknown = sorted(set(values) - all_names)
                if unknown:
                    raise ParamError(
                        f"{self.path} [{WILDCARD}]: unknown parameter(s) {', '.join(unknown)}"
                    )
                continue
            if section not in node_specs:
                raise ParamError(
                    f"{self.path}: unknown node section '{section}'; "
                    f"known: {', '.join(sorted(node_specs))}"
                )
        for node, specs in node_specs.items():
            self.for_node(node, list(specs), None, (extra_sections or {}).get(node, ()))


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
        raise ParamError(f"{path}: not valid YAML: {exc}") from exc
    if not isinstance(data, Mapping):
        raise ParamError(f"{path}: expected a map of node names to 'ros__parameters'")
    sections: dict[str, dict[str, Any]] = {}
    for node, body in data.items():
        if not isinstance(body, Mapping) or "ros__parameters" not in body:
            raise ParamError(f"{path}: section '{node}' must contain 'ros__parameters'")
        params = body["ros__parameters"]
        if not isinstance(params, Mapping):
            raise ParamError(f"{path}: '{node}.ros__parameters' must be a map")
        name = str(node) if str(node) == WILDCARD else str(node).lstrip("/")
        sections[name] = _flatten(params)
    return ParamsFile(path, sections)
