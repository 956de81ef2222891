"""The identification experiment as a node: it takes the servo's place (``mode: spool``) or
the balancer's (``mode: force``) and excites the rig inside a safety envelope.

* ``spool``: the spool setpoint is the excitation (:mod:`hydro_servo.excitation`, in m)
  plus an optional weak hold on the Casimir ``C_f`` (eq. 5), ``u_hold = -K_h (C_f -
  C_f0) / g_f`` (eq. 6), which keeps a locked piston's pressures from integrating away
  from the operating point; the fit uses the command actually sent, so the hold does not
  bias it.
* ``force``: ``F^d`` is the measured force at the start plus the excitation (in N); the
  force servo runs as usual.
* ``watch``: no excitation of its own; the balancer and the force servo drive a free
  piston (the pendulum catch), the node keeps the envelope. Its bag has the piston motion
  that tells the bulk moduli from the flow gains (:mod:`hydro_model.chamber_fit`).

Envelope, checked on every sample: both pressures inside ``[envelope_min_pressure_pa,
envelope_max_pressure_pa]``, ``|s| <= envelope_stroke_m``, and at most
``envelope_duration_s`` since the first sample. Leaving it aborts at that sample: the
e-stop is latched (``/rig/estop``: every node that drives the valve goes safe and stays
there until a reset) and, in ``spool`` mode, the explicit stop is sent for this and every
later sample; ``/diagnostics`` and the node's statistics say why and when.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from hydro_model import NOMINAL_SPECS, NominalParams, ParamSpec
from hydro_model.cylinder import casimir, driving_force, input_gain
from hydro_model.nominal import SPOOL_LIMIT_SPEC
from hydro_runtime import messages as m
from hydro_runtime import topics as T
from hydro_runtime.common import COMMON_SPECS
from hydro_runtime.node import Context, Node
from hydro_runtime.sensor_topics import SampleAssembler
from hydro_runtime.valve_command import valve_command, valve_stop

from .excitation import EXCITATION_KINDS, Excitation

__all__ = ["EXPERIMENT_MODES", "EXPERIMENT_SPECS", "ExperimentNode", "main"]

EXPERIMENT_MODES = ("spool", "force", "watch")
_F = "float"

EXPERIMENT_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("mode", "str", "", "what the excitation drives", choices=EXPERIMENT_MODES),
    ParamSpec("excitation", "str", "", "signal", choices=EXCITATION_KINDS),
    ParamSpec("spool_amplitude_m", _F, "m", "spool mode: excitation amplitude", 0.0, 1e-2),
    ParamSpec("force_amplitude_n", _F, "N", "force mode: excitation amplitude", 0.0, 1e5),
    ParamSpec("start_s", _F, "s", "excitation starts this long after the first sample", 0.0, 60.0),
    ParamSpec("excitation_s", _F, "s", "length of the excitation", 0.01, 3600.0),
    ParamSpec("f_start_hz", _F, "Hz", "chirp: first frequency", 0.01, 1e3),
    ParamSpec("f_stop_hz", _F, "Hz", "chirp: last frequency", 0.02, 1e3),
    ParamSpec("step_dwell_s", _F, "s", "steps: time on each level", 1e-3, 60.0),
    ParamSpec("prbs_bit_s", _F, "s", "prbs: time each bit is held", 1e-3, 10.0),
    ParamSpec("seed", "int", "", "prbs: seed of the sequence", 0, 2**31 - 1),
    ParamSpec("hold_gain_1_s", _F, "1/s", "spool mode: weak hold on C_f (0: none)", 0.0, 1e3),
    ParamSpec("gf_guard_pa", _F, "Pa", "smallest pressure drop used in g_f", 1.0, 1e6),
    ParamSpec("envelope_min_pressure_pa", _F, "Pa", "abort below this p+ or p-", 0.0, 1e8),
    ParamSpec("envelope_max_pressure_pa", _F, "Pa", "abort above this p+ or p-", 1e5, 1e8),
    ParamSpec("envelope_stroke_m", _F, "m", "abort beyond this |piston position|", 1e-4, 1.0),
    ParamSpec("envelope_duration_s", _F, "s", "abort this long after the first sample", 0.01, 7200),
    SPOOL_LIMIT_SPEC,
)


class ExperimentNode(Node):
    """Excites the rig (spool setpoint or ``F^d``) within its envelope; aborts safe."""

    NAME = "experiment"
    TICK_DIVIDER = 4
    SPECS = (*COMMON_SPECS, *NOMINAL_SPECS, *EXPERIMENT_SPECS)

    def __init__(self, params: Mapping[str, Any]) -> None:
        super().__init__(params)
        p = self.params
        if p["envelope_min_pressure_pa"] >= p["envelope_max_pressure_pa"]:
            raise ValueError("experiment: envelope_min_pressure_pa must be below the maximum")
        self.nominal = NominalParams.from_values(p)
        amplitude = p["spool_amplitude_m"] if p["mode"] == "spool" else p["force_amplitude_n"]
        self.excitation = Excitation(
            p["excitation"],
            amplitude,
            p["excitation_s"],
            p["f_start_hz"],
            p["f_stop_hz"],
            p["step_dwell_s"],
            p["prbs_bit_s"],
            seed=p["seed"],
        )
        self._samples = SampleAssembler()
        self._t0: int | None = None
        self._y0 = 0.0  # C_f at the first sample [N]
        self._f0 = 0.0  # driving force at the first sample [N]
        self.aborted = ""
        self.abort_time_s: float | None = None
        self.finished = False
        self.samples = 0
        self.commands = 0
        self.state = "waiting for the first sample"
        self._last_state = ""

    def setup(self, ctx: Context) -> None:
        self._cmd = ctx.publisher(T.VALVE_COMMAND) if self.params["mode"] == "spool" else None
        self._ref = ctx.publisher(T.FORCE_REF) if self.params["mode"] == "force" else None
        self._estop = ctx.publisher(T.ESTOP)
        self._diag = ctx.publisher(T.DIAGNOSTICS)
        ctx.subscribe(
            T.CAP_PRESSURE, lambda msg: self._part(msg, 0, msg.fluid_pressure), wake=False
        )
        ctx.subscribe(
            T.ROD_PRESSURE, lambda msg: self._part(msg, 1, msg.fluid_pressure), wake=False
        )
        ctx.subscribe(
            T.JOINT_STATES,
            lambda msg: self._part(msg, 2, msg.position[0] if len(msg.position) else math.nan),
        )

    def _part(self, msg: Any, index: int, value: float) -> None:
        stamp = m.stamp_ns(msg)
        parts = self._samples.add(stamp, index, float(value))
        if parts is not None:
            self._samples.done_stamp = stamp
            self._sample(stamp, *parts)

    def _violation(self, t_s: float, p_cap: float, p_rod: float, s_m: float) -> str:
        p = self.params
        lo, hi = p["envelope_min_pressure_pa"], p["envelope_max_pressure_pa"]
        for name, value in (("p+", p_cap), ("p-", p_rod)):
            if not math.isfinite(value):
                return f"{name} not finite"
            if value > hi:
                return f"{name} {value / 1e6:.3f} MPa above {hi / 1e6:g} MPa"
            if value < lo:
                return f"{name} {value / 1e6:.3f} MPa below {lo / 1e6:g} MPa"
        if not math.isfinite(s_m) or abs(s_m) > p["envelope_stroke_m"]:
            return f"piston at {s_m * 1e3:.2f} mm, beyond +-{p['envelope_stroke_m'] * 1e3:g} mm"
        if t_s > p["envelope_duration_s"]:
            return f"duration limit {p['envelope_duration_s']:g} s reached"
        return ""

    def _sample(self, stamp: int, p_cap: float, p_rod: float, s_m: float) -> None:
        self.samples += 1
        if self._t0 is None and math.isfinite(p_cap + p_rod + s_m):
            self._t0 = stamp
            self._y0 = casimir(self.nominal, s_m, p_cap, p_rod)
            self._f0 = driving_force(self.nominal, p_cap, p_rod)
        t_s = (stamp - (self._t0 if self._t0 is not None else stamp)) / 1e9
        if not self.aborted:
            why = self._violation(t_s, p_cap, p_rod, s_m)
            if why:
                self._abort(stamp, t_s, why)
        if self.aborted or self.finished:
            self._stop(stamp, self.aborted or "experiment finished")
            return
        t_exc = t_s - self.params["start_s"]
        if t_exc >= self.params["excitation_s"]:
            self.finished = True
            self.state = "finished: valve at its safe spool"
            self._stop(stamp, "experiment finished")
            return
        if self.params["mode"] == "watch":
            self.state = "watching the envelope"
            return
        x = self.excitation.sample(t_exc)
        if self._ref is not None:
            self._ref.publish(m.wrench_x(stamp, self._f0 + x))
        else:
            self._command(stamp, x, p_cap, p_rod, s_m)
        self.commands += 1
        self.state = "exciting" if t_exc >= 0 else "settling before the excitation"

    def _command(self, stamp: int, x_m: float, p_cap: float, p_rod: float, s_m: float) -> None:
        """Spool setpoint: excitation plus the weak hold on ``C_f`` (eqs. 5, 6)."""
        assert self._cmd is not None
        u = x_m
        k_h = self.params["hold_gain_1_s"]
        if k_h > 0.0:
            v_hold = -k_h * (casimir(self.nominal, s_m, p_cap, p_rod) - self._y0)  # [N/s]
            g = input_gain(
                self.nominal,
                s_m,
                p_cap,
                p_rod,
                1.0 if v_hold >= 0 else -1.0,
                self.params["gf_guard_pa"],
            )
            u += v_hold / g
        lim = self.params["spool_limit_m"]
        self._cmd.publish(valve_command(stamp, min(max(u, -lim), lim)))

    def _stop(self, stamp: int, why: str) -> None:
        if self._cmd is not None:  # the explicit stop: a command without a position
            self._cmd.publish(valve_stop(stamp, why))

    def _abort(self, stamp: int, t_s: float, why: str) -> None:
        self.aborted = why
        self.abort_time_s = t_s
        self.state = f"aborted at {t_s:.3f} s: {why}"
        self._estop.publish(m.bool_msg(True))
        self._stop(stamp, why)

    def tick(self) -> None:
        assert self.ctx is not None
        if self.state != self._last_state:
            self._last_state = self.state
            level = m.ERROR if self.aborted else m.OK
            self._diag.publish(
                m.diagnostic_array(self.ctx.now_ns(), [(level, self.NAME, self.state, {})])
            )

    def summary(self) -> dict[str, Any]:
        return {
            "experiment_mode": self.params["mode"],
            "experiment_excitation": self.params["excitation"],
            "experiment_samples": self.samples,
            "experiment_commands": self.commands,
            "experiment_aborted": self.aborted,
            "experiment_abort_time_s": self.abort_time_s,
            "experiment_finished": self.finished,
        }


def main(argv: Sequence[str] | None = None) -> int:
    """``ros2 run hydro_servo experiment`` / ``experiment`` console script."""
    from hydro_runtime.entry import run_node

    return run_node(ExperimentNode, argv)
