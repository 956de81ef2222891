"""Parameters of the SIL plant: the "true" rig that the nominal model (Table II) describes.

Every value and its source (Table II, the paper's text, or "assumed: why") is in
``config/rig.yaml`` next to the value; the specs below give units and allowed ranges.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from hydro_model.nominal import SPOOL_LIMIT_SPEC
from hydro_model.paramspec import ParamSpec, fields_from
from hydro_runtime.safety import SAFETY_SPECS

__all__ = ["PLANT_SPECS", "PlantParams"]

_F = "float"

PLANT_SPECS: tuple[ParamSpec, ...] = (
    # valve
    SPOOL_LIMIT_SPEC,
    ParamSpec("valve_natural_frequency_hz", _F, "Hz", "spool second-order bandwidth", 1.0, 5e3),
    ParamSpec("valve_damping_ratio", _F, "", "spool second-order damping ratio", 0.05, 5.0),
    ParamSpec("valve_flow_gain_scale", _F, "", "true / nominal flow gain (calibrated)", 0.1, 10.0),
    ParamSpec(
        "valve_null_leakage_m3_s", _F, "m^3/s", "supply-to-tank leakage at null spool", 0.0, 1e-3
    ),
    ParamSpec(
        "orifice_transition_pa", _F, "Pa", "laminar/turbulent transition pressure drop", 1e2, 1e6
    ),
    # hoses
    ParamSpec("hose_length_m", _F, "m", "length of each hose (paper: 1.9 m)", 0.01, 50.0),
    ParamSpec("hose_segments", "int", "", "lumped segments per hose", 1, 64),
    ParamSpec("oil_density_kg_m3", _F, "kg/m^3", "oil density", 500.0, 1500.0),
    ParamSpec("oil_viscosity_pa_s", _F, "Pa*s", "dynamic viscosity of the oil", 1e-4, 1.0),
    ParamSpec(
        "hose_unsteady_friction_scale",
        _F,
        "",
        "unsteady wall friction at high frequency / steady laminar friction",
        0.0,
        1000.0,
    ),
    ParamSpec(
        "hose_unsteady_time_constant_s",
        _F,
        "s",
        "time constant of the unsteady friction",
        1e-5,
        10.0,
    ),
    # cylinder
    ParamSpec("viscous_friction_ns_m", _F, "N*s/m", "cylinder viscous friction", 0.0, 1e6),
    ParamSpec("coulomb_friction_n", _F, "N", "cylinder Coulomb friction", 0.0, 1e5),
    ParamSpec("coulomb_velocity_m_s", _F, "m/s", "velocity scale of the Coulomb tanh", 1e-6, 1.0),
    ParamSpec("end_stop_stiffness_n_m", _F, "N/m", "end-stop contact stiffness", 1e3, 1e10),
    ParamSpec("end_stop_damping_ns_m", _F, "N*s/m", "end-stop contact damping", 0.0, 1e7),
    ParamSpec("joint_damping_nms_rad", _F, "N*m*s/rad", "joint bearing damping", 0.0, 1e3),
    ParamSpec("pendulum_damping_nms_rad", _F, "N*m*s/rad", "pendulum pivot damping", 0.0, 1e3),
    ParamSpec(
        "lock_piston", "bool", "", "clamp the mechanism (force-step experiments)", default=False
    ),
    ParamSpec("initial_joint_rad", _F, "rad", "joint angle phi at t = 0", -1.0, 1.0, default=0.0),
    ParamSpec(
        "initial_pendulum_rad", _F, "rad", "pendulum angle theta at t = 0", -1.5, 1.5, default=0.0
    ),
    # sensors
    ParamSpec("pressure_noise_pa", _F, "Pa", "pressure sensor noise (1 sigma)", 0.0, 1e6),
    ParamSpec("pressure_resolution_pa", _F, "Pa", "pressure sensor quantum", 0.0, 1e6),
    ParamSpec("position_resolution_m", _F, "m", "piston position sensor quantum", 0.0, 1e-2),
    ParamSpec("encoder_resolution_rad", _F, "rad", "joint and pendulum encoder quantum", 0.0, 0.1),
    ParamSpec("spool_noise_m", _F, "m", "spool position sensor noise (1 sigma)", 0.0, 1e-3),
    ParamSpec("seed", "int", "", "seed of the sensor-noise generator", 0, 2**31 - 1),
    # integration and initial state
    ParamSpec("substeps", "int", "", "RK4 substeps per tick", 1, 1000),
    ParamSpec("initial_cap_pressure_pa", _F, "Pa", "p+ at t = 0", 0.0, 1e8),
    ParamSpec("initial_rod_pressure_pa", _F, "Pa", "p- at t = 0", 0.0, 1e8),
    *SAFETY_SPECS,
)


@dataclass(frozen=True)
class PlantParams:
    """Typed view of :data:`PLANT_SPECS` (the mechanism is :class:`hydro_model.ChainParams`)."""

    spool_limit_m: float
    valve_natural_frequency_hz: float
    valve_damping_ratio: float
    valve_flow_gain_scale: float
    valve_null_leakage_m3_s: float
    orifice_transition_pa: float
    hose_length_m: float
    hose_segments: int
    oil_density_kg_m3: float
    oil_viscosity_pa_s: float
    hose_unsteady_friction_scale: float
    hose_unsteady_time_constant_s: float
    viscous_friction_ns_m: float
    coulomb_friction_n: float
    coulomb_velocity_m_s: float
    end_stop_stiffness_n_m: float
    end_stop_damping_ns_m: float
    joint_damping_nms_rad: float
    pendulum_damping_nms_rad: float
    pressure_noise_pa: float
    pressure_resolution_pa: float
    position_resolution_m: float
    encoder_resolution_rad: float
    spool_noise_m: float
    seed: int
    substeps: int
    initial_cap_pressure_pa: float
    initial_rod_pressure_pa: float
    safe_spool_m: float
    command_timeout_s: float
    lock_piston: bool
    initial_joint_rad: float
    initial_pendulum_rad: float

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> PlantParams:
        """Build from a validated parameter mapping (extra keys are ignored)."""
        return cls(**fields_from(cls, values))
