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
from .mechanism import MECHANISM_SPECS, ChainParams, cylinder_geometry, linearized_chain
from .nominal import NOMINAL_SPECS, NominalParams, UncertaintyFactor
from .paramspec import ParamError, ParamSpec, validate_values

__all__ = [
    "MECHANISM_SPECS",
    "NOMINAL_SPECS",
    "ChainParams",
    "NominalParams",
    "ParamError",
    "ParamSpec",
    "UncertaintyFactor",
    "casimir",
    "casimir_potential",
    "cylinder_geometry",
    "driving_force",
    "flows",
    "input_gain",
    "linearized_chain",
    "nominal_rhs",
    "orifice_gains",
    "stiffness",
    "validate_values",
    "volumes",
]
