"""The force-servo node: pressures, piston position and ``F^d`` in, spool command out.

It computes as soon as it holds a complete sensor sample (both pressures and the joint
states, all stamped with the same measurement time ``k``), with the newest force reference
if that is at most ``input_timeout_s`` older than the sample (in lockstep it is always the
reference computed from sample ``k``; over DDS it may be the one from ``k - 1``, which keeps
the balancer out of the sensor-to-valve path). The command for sample ``k`` leaves with the
stamp of sample ``k``. The tick is a watchdog: when no complete set arrived within
``input_timeout_s`` the servo stops commanding (the valve side then goes safe) and says so
on ``/diagnostics``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from hydro_model import NOMINAL_SPECS, NominalParams, ParamSpec
from hydro_model.cylinder import driving_force
from hydro_model.nominal import SPOOL_LIMIT_SPEC, TR_SPEC
from hydro_runtime import messages as m
from hydro_runtime import topics as T
from hydro_runtime.common import COMMON_SPECS
from hydro_runtime.node import Context, Node
from hydro_runtime.sensor_topics import SampleAssembler
from hydro_runtime.stats import Histogram
from hydro_runtime.valve_command import valve_command, valve_stop

from .servo import SERVO_KINDS, ForceServo, ServoSettings

__all__ = ["SERVO_SPECS", "ServoNode", "main"]

SERVO_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("servo", "str", "", "which force servo runs", choices=SERVO_KINDS),
    ParamSpec(
        "kp_1_s",
        "float",
        "1/s",
        "feedback gain Kp on C_f (same for both servos)",
        0.1,
        1e4,
        tunable=True,
    ),
    TR_SPEC,
    ParamSpec(
        "td_s",
        "float",
        "s",
        "conventional: pseudo-derivative time constant Td",
        1e-4,
        10.0,
        tunable=True,
    ),
    ParamSpec(
        "ki_1_s2",
        "float",
        "1/s^2",
        "proposed_i: integral gain Ki on C_f",
        0.0,
        1e6,
        default=300.0,
        tunable=True,
    ),
    ParamSpec("prewarp_hz", "float", "Hz", "Tustin prewarping frequency", 0.1, 1e4),
    ParamSpec("gf_guard_pa", "float", "Pa", "smallest pressure drop used in g_f", 1.0, 1e6),
    ParamSpec("input_timeout_s", "float", "s", "inputs older than this are stale", 1e-4, 10.0),
    ParamSpec(
        "enable_after_s",
        "float",
        "s",
        "command the safe spool until this time",
        0.0,
        1e6,
        default=0.0,
    ),
    ParamSpec(
        "restart_blend_s",
        "float",
        "s",
        "after an e-stop reset: the reference moves from the measured force to F^d with "
        "this time constant (bumpless restart)",
        1e-3,
        10.0,
        default=0.05,
    ),
    ParamSpec(
        "hold_timeout_s",
        "float",
        "s",
        "before the first F^d: hold the measured force at most this long, then stop "
        "commanding (the valve side goes safe)",
        0.0,
        3600.0,
        default=5.0,
    ),
    SPOOL_LIMIT_SPEC,
)


class ServoNode(Node):
    """Runs :class:`~hydro_servo.servo.ForceServo` on the rig's topics."""

    NAME = "force_servo"
    TICK_DIVIDER = 4  # event-driven: the tick is a watchdog, 250 Hz is plenty
    SPECS = (*COMMON_SPECS, *NOMINAL_SPECS, *SERVO_SPECS)

    def __init__(self, params: Mapping[str, Any]) -> None:
        super().__init__(params)
        p = self.params
        self.nominal = NominalParams.from_values(p)
        self.servo = self._servo(p)
        self.timeout_ns = round(p["input_timeout_s"] * 1e9)
        self.enable_ns = round(p["enable_after_s"] * 1e9)
        self._samples = SampleAssembler()
        self.skipped_stale_ref = 0
        self.ref_late = 0  # commands computed with an F^d more than one sample old
        self._ref: tuple[int, float] | None = None
        self._last_cmd_mono = 0
        self._enabled = False  # filters initialised
        self._first_stamp: int | None = None
        self.state = "waiting for inputs"
        self._last_state = ""
        self.commands = 0
        self.saturated = 0
        self.dropped = 0
        self._age = Histogram()  # sample stamp -> command sent, system clock [ns]
        self._estop = False
        self._halted = ""  # "e-stop latched" until a reset
        self._restart = False  # the next start is a restart: begin at the measured force
        self._blend: tuple[float, int] | None = None  # (measured force at restart, stamp)
        self.restarts = 0
        self.retunes = 0  # live tunings taken
        self._retuned = False  # the next start is a retuned servo's (not a reset's)
        self._rehold = False  # retuned while holding: the new filters start at the hold
        self.stops = 0
        self.skipped_old = 0
        self._ref_seen = False  # a fresh F^d has arrived once: the balancer has taken over
        self._hold: tuple[float, int] | None = None  # (measured force held, first stamp)
        self.hold_samples = 0

    def _servo(self, p: Mapping[str, Any]) -> ForceServo:
        return ForceServo(
            self.nominal,
            ServoSettings(
                p["servo"],
                p["kp_1_s"],
                p["tr_s"],
                p["td_s"],
                self.rate_hz,
                p["spool_limit_m"],
                p["gf_guard_pa"],
                p["prewarp_hz"],
                p["ki_1_s2"],
            ),
        )

    def apply_tuning(self, params: Mapping[str, Any]) -> str:
        """New gains (Kp, Tr, Td, Ki): a new servo, started bumplessly at the next sample as
        after a reset (filters in steady state for the measured force, the reference
        blending from it to F^d with ``restart_blend_s``)."""
        self.servo = self._servo(params)
        if self._enabled and self._ref_seen:
            self._enabled = False
            self._restart = self._retuned = True
        elif self._hold is not None:
            self._rehold = True
        self.retunes += 1
        return ""

    def setup(self, ctx: Context) -> None:
        self._pub = ctx.publisher(T.VALVE_COMMAND)
        self._diag = ctx.publisher(T.DIAGNOSTICS)
        # the plant publishes cap, rod, then joint states: the last one wakes the servo
        # a backlog (the process was stalled) is stale: the transport drops it undecoded
        fresh = self.timeout_ns / 1e9
        ctx.subscribe(T.CAP_PRESSURE, self._on_cap, wake=False, max_age_s=fresh)
        ctx.subscribe(T.ROD_PRESSURE, self._on_rod, wake=False, max_age_s=fresh)
        ctx.subscribe(T.FORCE_REF, self._on_ref, wake=False, max_age_s=fresh)
        ctx.subscribe(T.JOINT_STATES, self._on_js, max_age_s=fresh)
        ctx.subscribe(T.ESTOP, self._on_estop)
        ctx.subscribe(T.ESTOP_RESET, self._on_reset)
        self._last_cmd_mono = ctx.monotonic_ns()

    # --- e-stop: stop commanding; after a reset restart bumplessly ---------------------
    def _on_estop(self, msg: Any) -> None:
        self._estop = bool(msg.data)
        if self._estop:
            self._halted = "e-stop latched: not commanding"
            self._enabled = False

    def _on_reset(self, msg: Any) -> None:
        del msg
        if self._halted and not self._estop:
            self._halted = ""
            self._restart = True

    # --- inputs: gather each sample's three parts by stamp, compute when complete -----
    def _stop(self, stamp: int, why: str) -> None:
        """Tell the valve side at once that no command comes for this sample (a command
        without a position; the reason in its frame id): it goes safe now, not after its
        command timeout."""
        assert self.ctx is not None
        self._pub.publish(valve_stop(stamp, why))
        self.stops += 1

    def _part(self, stamp: int, index: int, value: float) -> None:
        if not math.isfinite(value):
            self.dropped += 1
            self._stop(stamp, "non-finite input")
            return
        parts = self._samples.add(stamp, index, value)
        if parts is not None:
            self._compute(stamp, parts)

    def _on_cap(self, msg: Any) -> None:
        self._part(m.stamp_ns(msg), 0, float(msg.fluid_pressure))

    def _on_rod(self, msg: Any) -> None:
        self._part(m.stamp_ns(msg), 1, float(msg.fluid_pressure))

    def _on_js(self, msg: Any) -> None:
        s = float(msg.position[0]) if len(msg.position) else math.nan
        self._part(m.stamp_ns(msg), 2, s if math.isfinite(s) else math.inf)

    def _on_ref(self, msg: Any) -> None:
        f = float(msg.wrench.force.x)
        if not math.isfinite(f):
            self.dropped += 1
            self._ref = None  # a broken balancer: stop at the next sample, not on timeout
            return
        self._ref = (m.stamp_ns(msg), f)

    def _compute(self, stamp: int, parts: list[float]) -> None:
        if not math.isfinite(parts[2]):
            self.dropped += 1
            self._stop(stamp, "non-finite input")
            return
        if self._halted:
            self._samples.done_stamp = stamp
            self.state = self._halted
            return
        if self.ctx is not None and self.ctx.now_ns() - stamp > self.timeout_ns:
            # a backlog (the process was stalled): its commands would be dropped as stale;
            # skip to the newest sample instead of computing them
            self._samples.done_stamp = stamp
            self.skipped_old += 1
            return
        if self._first_stamp is None:
            self._first_stamp = stamp  # the control-start delay counts from the first sample
        disabled = stamp - self._first_stamp < self.enable_ns
        # fresh: younger than input_timeout_s (the valve side's command timeout counts from
        # the same sample, so the chain balancer -> servo -> valve stays within it)
        ref_ok = self._ref is not None and stamp - self._ref[0] < self.timeout_ns
        hold = None
        if not ref_ok and not disabled and not self._ref_seen:
            hold = self._hold_force(stamp, parts)
        if not ref_ok and not disabled and hold is None:
            self.skipped_stale_ref += 1
            self._stop(stamp, "stale force reference")
            return  # no fresh reference: stop commanding, the watchdog reports it
        self._samples.done_stamp = stamp
        assert self.ctx is not None
        p_cap, p_rod, s_m = parts
        out = None
        if hold is not None:
            out = self.servo.update(hold, s_m, p_cap, p_rod)
        elif ref_ok:
            assert self._ref is not None
            f_ref = self._ref[1]
            if 2 * (stamp - self._ref[0]) > 3 * self.period_ns:
                self.ref_late += 1  # older than the one sample the DDS path allows for
            if not self._ref_seen and self._hold is not None:
                # the balancer takes over from the held force without a jump
                self._blend = (self._hold[0], stamp)
            self._ref_seen = True
            if not self._enabled and self._restart:
                # after a reset: filters in steady state for the measured force, and a
                # reference that moves from it to F^d (no jump in the spool command)
                f0 = driving_force(self.nominal, p_cap, p_rod)
                self.servo.reset(f0, s_m)
                self._blend = (f0, stamp)
                self._restart = False
                self._enabled = True
                if self._retuned:
                    self._retuned = False
                else:
                    self.restarts += 1
            elif not self._enabled:
                # the filters run from the first sample on, so a reference step that
                # coincides with the start of control reaches the feedforward as a step
                self.servo.reset(f_ref, s_m)
                self._enabled = True
            if self._blend is not None:
                f0, t0 = self._blend
                w = math.exp(-(stamp - t0) / (self.params["restart_blend_s"] * 1e9))
                f_ref = f_ref + (f0 - f_ref) * w
                if w < 1e-3:
                    self._blend = None
            out = self.servo.update(f_ref, s_m, p_cap, p_rod)
        if disabled or out is None:
            u = 0.0
            self.state = f"disabled for the first {self.enable_ns / 1e9:g} s"
        else:
            u = out.u_m
            self.saturated += out.saturated
            self.state = "holding the measured force until F^d arrives" if hold else "ok"
        self._pub.publish(valve_command(stamp, u))
        self._age.add(self.ctx.now_ns() - stamp)
        self.commands += 1
        self._last_cmd_mono = self.ctx.monotonic_ns()

    def _hold_force(self, stamp: int, parts: list[float]) -> float | None:
        """Before the balancer's first F^d: the force measured at the first such sample,
        held for at most ``hold_timeout_s`` (None: not holding, stop commanding)."""
        if self._hold is None:
            p_cap, p_rod, s_m = parts
            f0 = driving_force(self.nominal, p_cap, p_rod)
            self.servo.reset(f0, s_m)  # filters in steady state for the measured force
            self._enabled = True
            self._hold = (f0, stamp)
        elif self._rehold:  # a retuned servo holds the same force from steady state
            self.servo.reset(self._hold[0], parts[2])
            self._rehold = False
        if stamp - self._hold[1] > round(self.params["hold_timeout_s"] * 1e9):
            return None
        self.hold_samples += 1
        return self._hold[0]

    def tick(self) -> None:
        assert self.ctx is not None
        if self._halted:
            self.state = self._halted
        elif self.ctx.monotonic_ns() - self._last_cmd_mono > self.timeout_ns:
            self.state = "inputs stale: not commanding"
        if self.state != self._last_state:
            self._last_state = self.state
            level = (
                m.OK
                if self.state == "ok" or self.state.startswith(("disabled", "hold"))
                else m.WARN
            )
            self._diag.publish(
                m.diagnostic_array(
                    self.ctx.now_ns(),
                    [
                        (
                            level,
                            "force_servo",
                            self.state,
                            {
                                "servo": self.params["servo"],
                                "dropped_non_finite": str(self.dropped),
                            },
                        )
                    ],
                )
            )

    def summary(self) -> dict[str, Any]:
        age = self._age.summary_us("servo_compute_age")
        return {
            "servo_commands": self.commands,
            "servo_restarts": self.restarts,
            "servo_retunes": self.retunes,
            "servo_stops": self.stops,
            "servo_skipped_old": self.skipped_old,
            "servo_saturated": self.saturated,
            "servo_dropped_non_finite": self.dropped,
            "servo_skipped_incomplete": self._samples.skipped_incomplete,
            "servo_skipped_stale_ref": self.skipped_stale_ref,
            "servo_ref_late": self.ref_late,
            "servo_hold_samples": self.hold_samples,
            "servo_compute_age_p50_us": age["servo_compute_age_p50_us"],
            "servo_compute_age_p99_us": age["servo_compute_age_p99_us"],
        }


def main(argv: Sequence[str] | None = None) -> int:
    """``ros2 run hydro_servo force_servo`` / ``force_servo`` console script."""
    from hydro_runtime.entry import run_node

    return run_node(ServoNode, argv)
