"""hydro_model: the physics shared by the SIL plant and the servo (paper eqs. 1-7, Table II)."""

from .cylinder import (
    casimir,
    casimir_potential,
    driving_force,
    flows,
    input_gain,
    nominal_rhs,
    orifice_gains,
    stiffness,
    volumes,
)
from .nominal import NOMINAL_SPECS, NominalParams, UncertaintyFactor
from .paramspec import ParamError, ParamSpec, validate_values

__all__ = [
    "NOMINAL_SPECS",
    "NominalParams",
    "ParamError",
    "ParamSpec",
    "UncertaintyFactor",
    "casimir",
    "casimir_potential",
    "driving_force",
    "flows",
    "input_gain",
    "nominal_rhs",
    "orifice_gains",
    "stiffness",
    "validate_values",
    "volumes",
]
