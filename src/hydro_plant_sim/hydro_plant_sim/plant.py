"""The SIL plant as a block: spool command in, sensor samples out, advanced one tick a call."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from hydro_model import ChainParams, NominalParams
from hydro_model.cylinder import edge_gains

from . import dynamics as dyn
from .params import PlantParams

__all__ = ["Ahead", "HydraulicPlant", "Measurement", "TrueState", "quantize", "sensor_values"]


@dataclass(frozen=True)
class Measurement:
    """One sensor sample, as the rig's sensors would report it (SI units)."""

    t_s: float
    cap_pressure_pa: float
    rod_pressure_pa: float
    piston_m: float
    joint_rad: float
    pendulum_rad: float
    spool_m: float


class Ahead(NamedTuple):
    """A tick integrated ahead (:meth:`HydraulicPlant.step_ahead`)."""

    u_cmd_m: float
    from_tick: int
    x: np.ndarray


@dataclass(frozen=True)
class TrueState:
    """Noise-free plant state, for analysis and tests."""

    t_s: float
    spool_m: float
    piston_m: float
    piston_rate_m_s: float
    joint_rad: float
    joint_rate_rad_s: float
    pendulum_rad: float
    pendulum_rate_rad_s: float
    cap_pressure_pa: float
    rod_pressure_pa: float
    valve_cap_pressure_pa: float
    valve_rod_pressure_pa: float


def pack_parameters(pp: PlantParams, nom: NominalParams, chain: ChainParams) -> np.ndarray:
    """Pack the true plant parameters into the vector the compiled kernels read."""
    prm = np.zeros(dyn.N_PRM)
    n = pp.hose_segments
    scale = pp.valve_flow_gain_scale
    cs, ct, rs, rt = edge_gains(nom)
    area = nom.cap_pipe_volume_m3 / pp.hose_length_m  # hose bore from pipe volume and length
    diameter = math.sqrt(4.0 * area / math.pi)
    seg = pp.hose_length_m / n
    a, b, g0 = chain.lever_base_m, chain.lever_link_m, chain.lever_angle_rad
    laminar = 128.0 * pp.oil_viscosity_pa_s * seg / (math.pi * diameter**4)
    values = {
        dyn.P_SUPPLY: nom.supply_pressure_pa,
        dyn.P_BC: nom.cap_bulk_modulus_pa,
        dyn.P_BR: nom.rod_bulk_modulus_pa,
        dyn.P_AC: nom.cap_area_m2,
        dyn.P_AR: nom.rod_area_m2,
        dyn.P_SMAX: nom.cap_stroke_m,
        dyn.P_HALF: 0.5 * nom.stroke_m,
        dyn.P_SMIN: nom.rod_stroke_m,
        dyn.P_K_CS: scale * cs,
        dyn.P_K_CT: scale * ct,
        dyn.P_K_RS: scale * rs,
        dyn.P_K_RT: scale * rt,
        # null leakage: two paths P->A->T and P->B->T, each two laminar edges in series
        dyn.P_LEAK: pp.valve_null_leakage_m3_s / nom.supply_pressure_pa,
        dyn.P_DPT: pp.orifice_transition_pa,
        dyn.P_UMAX: pp.spool_limit_m,
        dyn.P_WV: 2.0 * math.pi * pp.valve_natural_frequency_hz,
        dyn.P_ZV: pp.valve_damping_ratio,
        dyn.P_NSEG: n,
        dyn.P_VSEG_C: nom.cap_pipe_volume_m3 / n,
        dyn.P_VSEG_R: nom.rod_pipe_volume_m3 / n,
        dyn.P_INERT: pp.oil_density_kg_m3 * seg / area,
        dyn.P_RES: laminar,
        dyn.P_RES_U: pp.hose_unsteady_friction_scale * laminar,
        dyn.P_TAU_U: pp.hose_unsteady_time_constant_s,
        dyn.P_MP: chain.piston_mass_kg,
        dyn.P_DV: pp.viscous_friction_ns_m,
        dyn.P_FC: pp.coulomb_friction_n,
        dyn.P_VC: pp.coulomb_velocity_m_s,
        dyn.P_KST: pp.end_stop_stiffness_n_m,
        dyn.P_CST: pp.end_stop_damping_ns_m,
        dyn.P_L1: chain.link_length_m,
        dyn.P_LC1: chain.link_com_m,
        dyn.P_M1: chain.link_mass_kg,
        dyn.P_I1: chain.link_inertia_kgm2,
        dyn.P_LO1: a,
        dyn.P_LO2: b,
        dyn.P_GAM0: g0,
        dyn.P_CJ: pp.joint_damping_nms_rad,
        dyn.P_CP: pp.pendulum_damping_nms_rad,
        dyn.P_G: chain.gravity_m_s2,
        dyn.P_M2: nom.pendulum_mass_kg,
        dyn.P_L2: nom.pendulum_com_m,
        dyn.P_I2: nom.pendulum_inertia_kgm2,
        dyn.P_ELL0: math.sqrt(a * a + b * b - 2.0 * a * b * math.cos(g0)),
    }
    for k, v in values.items():
        prm[k] = v
    return prm


class HydraulicPlant:
    """Valve, two 1.9 m hoses, cylinder and the two-link chain, with seeded sensors.

    ``step(u)`` holds the spool command ``u`` [m] over one tick of ``tick_s`` and
    integrates with ``substeps`` RK4 steps; ``measure()`` samples the sensors.
    """

    NOISE_BLOCK = 4096

    def __init__(
        self,
        params: PlantParams,
        nominal: NominalParams,
        chain: ChainParams,
        tick_s: float = 1e-3,
        locked: bool = False,
    ) -> None:
        self.params = params
        self.nominal = nominal
        self.tick_s = tick_s
        self.locked = locked
        self.chain = chain
        self.prm = pack_parameters(params, nominal, chain)
        self.n_seg = params.hose_segments
        self.x = np.zeros(dyn.state_size(self.n_seg))
        self.t_s = 0.0
        self.ticks = 0
        self._rng = np.random.default_rng(params.seed)
        self._noise = np.empty((0, 3))
        self._noise_i = 0
        #: what :func:`sensor_values` reads of the parameters: pressure noise and
        #: resolution [Pa], position [m] and encoder [rad] resolution, spool noise [m]
        self.sensor_cfg = tuple(
            float(v)
            for v in (
                params.pressure_noise_pa,
                params.pressure_resolution_pa,
                params.position_resolution_m,
                params.encoder_resolution_rad,
                params.spool_noise_m,
            )
        )
        self.reset()
        self._warm_up()

    def _warm_up(self) -> None:
        """Run the compiled kernels once on a scratch state (loads numba's cache now,
        not in the first real-time tick)."""
        scratch = self.x.copy()
        dyn.rk4_tick(scratch, 0.0, self.prm, self.locked, self.tick_s, 1)
        dyn.cylinder_geometry(self.prm, float(self.x[2]))

    # --- state -----------------------------------------------------------------------
    @property
    def cap_port(self) -> int:
        """Index of the cap pressure at the cylinder port (sensor location)."""
        return int(dyn.side_offset(0, self.n_seg)) + self.n_seg

    @property
    def rod_port(self) -> int:
        """Index of the rod pressure at the cylinder port (sensor location)."""
        return int(dyn.side_offset(1, self.n_seg)) + self.n_seg

    @property
    def pressure_indices(self) -> np.ndarray:
        """State indices of every node pressure (both hoses)."""
        n = self.n_seg
        c, r = int(dyn.side_offset(0, n)), int(dyn.side_offset(1, n))
        return np.r_[c : c + n + 1, r : r + n + 1]

    def reset(
        self,
        joint_rad: float = 0.0,
        pendulum_rad: float = 0.0,
        cap_pressure_pa: float | None = None,
        rod_pressure_pa: float | None = None,
    ) -> None:
        """Rest state: fluid at rest, the given angles and pressures (defaults: params)."""
        pc = self.params.initial_cap_pressure_pa if cap_pressure_pa is None else cap_pressure_pa
        pr = self.params.initial_rod_pressure_pa if rod_pressure_pa is None else rod_pressure_pa
        n = self.n_seg
        x = np.zeros_like(self.x)
        x[2] = joint_rad
        x[3] = pendulum_rad
        c, r = int(dyn.side_offset(0, n)), int(dyn.side_offset(1, n))
        x[c : c + n + 1] = pc
        x[r : r + n + 1] = pr
        self.x = x
        self.t_s = 0.0
        self.ticks = 0

    def set_supply_pressure(self, pressure_pa: float) -> None:
        """The supply pressure p_s [Pa] from the next step on (0: the pump off, the supply
        port at tank pressure)."""
        if not math.isfinite(pressure_pa) or pressure_pa < 0.0:
            raise ValueError(f"supply pressure must be finite and >= 0 Pa, got {pressure_pa}")
        self.prm[dyn.P_SUPPLY] = float(pressure_pa)

    @property
    def supply_pressure_pa(self) -> float:
        """The supply pressure p_s [Pa] the plant integrates with."""
        return float(self.prm[dyn.P_SUPPLY])

    def step_ahead(self, u_cmd_m: float) -> Ahead:
        """The state one tick on with ``u_cmd_m`` held, without advancing: integrated as
        soon as the command is known, adopted by :meth:`step` if it gets the same command."""
        if not math.isfinite(u_cmd_m):
            raise ValueError(f"spool command must be finite, got {u_cmd_m!r}")
        x = self.x.copy()
        dyn.rk4_tick(x, u_cmd_m, self.prm, self.locked, self.tick_s, self.params.substeps)
        return Ahead(u_cmd_m, self.ticks, x)

    def step(self, u_cmd_m: float, ahead: Ahead | None = None) -> None:
        """Advance one tick with spool command ``u_cmd_m`` held constant; ``ahead`` (from
        :meth:`step_ahead` on this state): taken as the result when made with ``u_cmd_m``."""
        if not math.isfinite(u_cmd_m):
            raise ValueError(f"spool command must be finite, got {u_cmd_m!r}")
        if ahead is not None and ahead.u_cmd_m == u_cmd_m and ahead.from_tick == self.ticks:
            self.x = ahead.x
        else:
            dyn.rk4_tick(self.x, u_cmd_m, self.prm, self.locked, self.tick_s, self.params.substeps)
        self.ticks += 1
        self.t_s = self.ticks * self.tick_s

    def piston(self) -> tuple[float, float]:
        """Piston displacement [m] and velocity [m/s]."""
        s, r, _ = dyn.cylinder_geometry(self.prm, float(self.x[2]))
        return s, (0.0 if self.locked else r * float(self.x[4]))

    def truth(self) -> TrueState:
        """The noise-free state now."""
        s, sd = self.piston()
        x = self.x
        return TrueState(
            t_s=self.t_s,
            spool_m=float(x[0]),
            piston_m=s,
            piston_rate_m_s=sd,
            joint_rad=float(x[2]),
            joint_rate_rad_s=float(x[4]),
            pendulum_rad=float(x[3]),
            pendulum_rate_rad_s=float(x[5]),
            cap_pressure_pa=float(x[self.cap_port]),
            rod_pressure_pa=float(x[self.rod_port]),
            valve_cap_pressure_pa=float(x[dyn.side_offset(0, self.n_seg)]),
            valve_rod_pressure_pa=float(x[dyn.side_offset(1, self.n_seg)]),
        )

    def energy(self) -> float:
        """Mechanical plus hydraulic energy [J] (see :func:`dynamics.energy`)."""
        return dyn.energy(self.x, self.prm)

    # --- sensors ---------------------------------------------------------------------
    def _draw(self) -> np.ndarray:
        if self._noise_i >= len(self._noise):
            self._noise = self._rng.standard_normal((self.NOISE_BLOCK, 3))
            self._noise_i = 0
        row = self._noise[self._noise_i]
        self._noise_i += 1
        return row

    @property
    def rng(self) -> np.random.Generator:
        """The sensors' noise stream (blocks of ``NOISE_BLOCK`` x 3 standard normals)."""
        return self._rng

    def measure(self) -> Measurement:
        """Sample every sensor: noise and quantisation as configured, seeded RNG."""
        z = self._draw()
        cap, rod, piston, joint, pendulum, spool = sensor_values(
            self.x, self.prm, self.cap_port, self.rod_port, z, self.sensor_cfg
        )
        return Measurement(
            t_s=self.t_s,
            cap_pressure_pa=float(cap),
            rod_pressure_pa=float(rod),
            piston_m=float(piston),
            joint_rad=float(joint),
            pendulum_rad=float(pendulum),
            spool_m=float(spool),
        )


def quantize(value: float, quantum: float) -> float:
    """``value`` rounded to a multiple of ``quantum`` (half to even; ``quantum <= 0``: as
    it is)."""
    v = float(value)  # a numpy scalar rounds slowly
    return v if quantum <= 0.0 else round(v / quantum) * quantum


def sensor_values(
    x: Any, prm: Any, cap_port: int, rod_port: int, z: Any, cfg: Any
) -> tuple[float, float, float, float, float, float]:
    """One sensor sample of state ``x``: pressures at the cylinder ports [Pa], piston [m],
    joint and pendulum angles [rad], spool [m]; noise ``z`` (three standard normals),
    ``cfg`` as :attr:`HydraulicPlant.sensor_cfg`. Written once for the node and for batched
    runs (which compile it with numba); a finite state only."""
    noise_pa, res_pa, res_m, res_rad, spool_noise_m = cfg[0], cfg[1], cfg[2], cfg[3], cfg[4]
    s = dyn.cylinder_geometry(prm, x[2])[0]
    return (
        quantize(x[cap_port] + noise_pa * z[0], res_pa),
        quantize(x[rod_port] + noise_pa * z[1], res_pa),
        quantize(s, res_m),
        quantize(x[2], res_rad),
        quantize(x[3], res_rad),
        x[0] + spool_noise_m * z[2],
    )
