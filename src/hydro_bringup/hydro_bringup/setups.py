"""Where the parameter file is, which node reads which parameters, and typed views of them."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

from hydro_model import ChainParams, NominalParams, ParamSpec
from hydro_model.paramspec import ParamError
from hydro_plant_sim.params import PlantParams
from hydro_runtime.config_paths import find_config
from hydro_runtime.node import Node
from hydro_runtime.params_file import ParamStack
from hydro_runtime.registry import node_classes

__all__ = [
    "NODE_CLASSES",
    "NODE_SPECS",
    "Setup",
    "default_params_file",
    "load_setup",
    "on_base",
    "params_paths",
    "parse_set_args",
]

#: every node class of the installed packages (their ``hydro.nodes`` entry points)
NODE_CLASSES: dict[str, type[Node]] = node_classes()
NODE_SPECS: dict[str, tuple[ParamSpec, ...]] = {n: c.SPECS for n, c in NODE_CLASSES.items()}


def default_params_file() -> Path:
    """``$HYDRO_PARAMS``, else the repo's ``config/rig.yaml``, else the installed share copy."""
    env = os.environ.get("HYDRO_PARAMS")
    return Path(env) if env else find_config("rig.yaml")


ParamsArg = str | Path | Sequence[str | Path] | None


def on_base(paths: Sequence[str | Path]) -> list[Path]:
    """``--params`` files layered on the default file (:func:`default_params_file`), which
    comes first unless the user named it first already."""
    base = default_params_file()
    given = [Path(p) for p in paths]
    if given and given[0].resolve() == base.resolve():
        return given
    return [base, *given]


def params_paths(params: ParamsArg) -> list[Path]:
    """``--params`` as given (one file or several, later ones win), else the default file."""
    if params is None or (not isinstance(params, str | Path) and not params):
        return [default_params_file()]
    if isinstance(params, str | Path):
        return [Path(params)]
    return [Path(p) for p in params]


@dataclass(frozen=True)
class Setup:
    """Validated parameters of one run, per node, with typed views."""

    paths: tuple[Path, ...]
    values: dict[str, dict[str, Any]]

    @property
    def path(self) -> Path:
        """The first parameter file (the base; later files are overlays)."""
        return self.paths[0]

    @property
    def nominal(self) -> NominalParams:
        """Table II (what the servo believes)."""
        return NominalParams.from_values(self.values["plant_sim"])

    @property
    def plant(self) -> PlantParams:
        """The SIL plant's true parameters."""
        return PlantParams.from_values(self.values["plant_sim"])

    @property
    def chain(self) -> ChainParams:
        """The mechanism (link, lever, piston mass)."""
        return ChainParams.from_values(self.values["plant_sim"])

    @property
    def rate_hz(self) -> float:
        """Node rate [Hz]."""
        return float(self.values["plant_sim"]["rate_hz"])


def _stamp(path: str | Path) -> tuple[int, int]:
    """A file's modification time [ns] and size (0, 0 when it cannot be read: the parse
    then says why)."""
    try:
        st = Path(path).stat()
    except OSError:
        return 0, 0
    return st.st_mtime_ns, st.st_size


@lru_cache(maxsize=32)
def _parsed(files: tuple[tuple[str, int, int], ...]) -> ParamStack:
    """The parameter files parsed, once per content stamp (a sweep loads the same files
    for every run)."""
    return ParamStack.load([f[0] for f in files])


def load_setup(
    params: ParamsArg = None, overrides: Mapping[str, Mapping[str, Any]] | None = None
) -> Setup:
    """Load and validate every node's parameters (:class:`ParamStack` rules): the files in
    order, then ``overrides[node][key]`` (``--set node.key=value``)."""
    paths = params_paths(params)
    stack = _parsed(tuple((str(p), *_stamp(p)) for p in paths))
    stack.check_sections(NODE_SPECS)
    overrides = overrides or {}
    unknown = sorted(set(overrides) - set(NODE_CLASSES))
    if unknown:
        raise ParamError(
            f"--set: unknown node(s) {', '.join(unknown)}; known: {', '.join(NODE_CLASSES)}"
        )
    values = {
        name: stack.for_node(
            "/" + name,
            cls.SPECS,
            cls.PARAM_SECTIONS,
            overrides.get(name),
            override_origin=f"--set {name}.KEY=VALUE",
        )
        for name, cls in NODE_CLASSES.items()
    }
    return Setup(tuple(paths), values)


def parse_set_args(items: Sequence[str]) -> dict[str, dict[str, Any]]:
    """``--set NODE.KEY=VALUE`` arguments -> ``{node: {key: value}}`` (YAML values)."""
    from hydro_runtime.params_file import parse_value

    out: dict[str, dict[str, Any]] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        node, dot, name = key.partition(".")
        if not sep or not dot:
            raise ParamError(f"--set expects NODE.KEY=VALUE, got {item!r}")
        out.setdefault(node, {})[name] = parse_value(raw)
    return out
