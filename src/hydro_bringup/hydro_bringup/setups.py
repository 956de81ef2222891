"""Where the parameter file is, which node reads which parameters, and typed views of them."""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hydro_can_driver.emulator_node import RigEmulatorNode
from hydro_can_driver.node import CanDriverNode
from hydro_model import ChainParams, NominalParams, ParamSpec
from hydro_pendulum.node import BalancerNode
from hydro_plant_sim.node import PlantNode
from hydro_plant_sim.params import PlantParams
from hydro_runtime.config_paths import find_config
from hydro_runtime.node import Node
from hydro_runtime.params_file import ParamsFile, load_params_file
from hydro_runtime.recorder_node import RecorderNode
from hydro_servo.node import ServoNode
from hydro_servo.reference import ForceStepNode

__all__ = ["NODE_CLASSES", "NODE_SPECS", "Setup", "default_params_file", "load_setup"]

NODE_CLASSES: dict[str, type[Node]] = {
    cls.NAME: cls
    for cls in (
        PlantNode,
        ServoNode,
        BalancerNode,
        ForceStepNode,
        RecorderNode,
        CanDriverNode,
        RigEmulatorNode,
    )
}
NODE_SPECS: dict[str, tuple[ParamSpec, ...]] = {n: c.SPECS for n, c in NODE_CLASSES.items()}


def default_params_file() -> Path:
    """``$HYDRO_PARAMS``, else the repo's ``config/rig.yaml``, else the installed share copy."""
    env = os.environ.get("HYDRO_PARAMS")
    return Path(env) if env else find_config("rig.yaml")


@dataclass(frozen=True)
class Setup:
    """Validated parameters of one run, per node, with typed views."""

    path: Path
    values: dict[str, dict[str, Any]]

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


def load_setup(
    path: str | Path | None = None, overrides: Mapping[str, Mapping[str, Any]] | None = None
) -> Setup:
    """Load and validate the whole file; ``overrides[node][key]`` replace values."""
    pf: ParamsFile = load_params_file(path or default_params_file())
    extra = {n: c.PARAM_SECTIONS for n, c in NODE_CLASSES.items()}
    pf.validate_all(NODE_SPECS, extra)
    values = {
        node: pf.for_node(node, list(specs), (overrides or {}).get(node), extra[node])
        for node, specs in NODE_SPECS.items()
    }
    return Setup(pf.path, values)
