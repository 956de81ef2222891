"""The rig's calibration as a node (``hydro calibrate``): the sensors' offsets and the
valve's null, measured from the valve side's samples, checked against plausible ranges.

* ``sensors`` (pump off, lines vented, joint pinned in its reference pose, pendulum held
  upright in its jig): the valve stays disarmed; after ``settle_s`` the node averages
  ``average_s`` of samples. Each offset is the mean reading less the pose's true value
  (zero gauge pressure; ``reference_*`` for the positions). A reading that is not steady
  (its standard deviation above ``max_*_noise``) or an offset beyond its plausible range
  fails the step, naming the sensor, the reading and the range.
* ``null`` (pump on, still pinned): the node arms the valve (``/rig/arm``), then sweeps
  the spool setpoint slowly over ``+-null_sweep_m`` up and down, once each. With the
  ports blocked by the pinned piston the load pressure ``p+ - p-`` changes sign where the
  valve passes no flow; a straight line through the samples near the crossing gives the
  setpoint there on the way up and on the way down (the pressures lag the spool: the mean
  of the two cancels the lag, their difference is reported). The null is that mean.

The node never writes a file: :attr:`result` holds the values (the driver's
:data:`~hydro_can_driver.offsets.OFFSET_SPECS` names) and :attr:`error` why the step
failed; ``hydro calibrate`` writes the overlay.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Mapping
from typing import Any

from hydro_model import NOMINAL_SPECS, ParamSpec
from hydro_model.nominal import SPOOL_LIMIT_SPEC
from hydro_runtime import messages as m
from hydro_runtime import topics as T
from hydro_runtime.common import COMMON_SPECS
from hydro_runtime.node import Context, Node
from hydro_runtime.topics import ARM_ANSWER, ARMED
from hydro_runtime.valve_command import valve_command, valve_stop

__all__ = ["CALIBRATION_STEPS", "CalibrationNode"]

CALIBRATION_STEPS = ("sensors", "null")
_F = "float"
#: the driver's diagnostics status (said on a timeout)
_DRIVER = "can_driver"
_SUPPLY = tuple(s for s in NOMINAL_SPECS if s.name == "supply_pressure_pa")


class CalibrationNode(Node):
    """Measures offsets (``sensors``) or the valve's null (``null``); see the module."""

    NAME = "calibrate"
    SPECS = (
        *COMMON_SPECS,
        *_SUPPLY,
        SPOOL_LIMIT_SPEC,
        ParamSpec("step", "str", "", "what to measure", choices=CALIBRATION_STEPS),
        ParamSpec("settle_s", _F, "s", "wait this long before measuring", 0.0, 60.0),
        ParamSpec("average_s", _F, "s", "sensors: average the readings this long", 0.05, 600.0),
        ParamSpec("reference_piston_m", _F, "m", "piston position in the pinned pose", -0.05, 0.05),
        ParamSpec("reference_joint_rad", _F, "rad", "joint angle in the pinned pose", -1.0, 1.0),
        ParamSpec("reference_pendulum_rad", _F, "rad", "pendulum angle in its jig", -1.0, 1.0),
        ParamSpec("max_pressure_offset_pa", _F, "Pa", "plausible |pressure offset|", 0.0, 1e6),
        ParamSpec("max_pressure_noise_pa", _F, "Pa", "steady: pressure std below", 0.0, 1e6),
        ParamSpec("max_piston_offset_m", _F, "m", "plausible |piston offset|", 0.0, 0.05),
        ParamSpec("max_angle_offset_deg", _F, "deg", "plausible |encoder offset|", 0.0, 180.0),
        ParamSpec("max_angle_noise_deg", _F, "deg", "steady: angle std below", 0.0, 10.0),
        ParamSpec("max_piston_noise_m", _F, "m", "steady: piston std below", 0.0, 0.01),
        ParamSpec("null_sweep_m", _F, "m", "null: sweep the setpoint over +- this", 1e-7, 1e-3),
        ParamSpec("null_sweep_s", _F, "s", "null: one way of the sweep takes this long", 0.1, 600),
        ParamSpec("max_valve_null_m", _F, "m", "plausible |valve null|", 0.0, 1e-3),
        ParamSpec("arm_timeout_s", _F, "s", "null: the valve must be armed within this", 0.1, 60),
    )  # fmt: skip

    def __init__(self, params: Mapping[str, Any]) -> None:
        super().__init__(params)
        self.result: dict[str, float] = {}
        self.report: dict[str, float] = {}  # what else was measured (noise, hysteresis)
        self.error = ""
        self.done = False
        self.state = "waiting for the first sample"
        self._t0: int | None = None
        self._parts: dict[str, tuple[int, float]] = {}
        self._rows: list[tuple[float, ...]] = []  # sensors: (p+, p-, s, phi, theta)
        self._sweep: list[tuple[float, float, float]] = []  # null: (t, u, p+ - p-)
        self._armed_at: int | None = None
        self.driver_says = ""  # the driver's last status or arm answer
        self._arm_sent = False
        self._arm_asked = 0

    def setup(self, ctx: Context) -> None:
        self._cmd = ctx.publisher(T.VALVE_COMMAND)
        self._arm = ctx.publisher(T.ARM)
        self._diag = ctx.publisher(T.DIAGNOSTICS)
        for topic, key in ((T.CAP_PRESSURE, "cap"), (T.ROD_PRESSURE, "rod")):
            ctx.subscribe(topic, self._pressure(key), wake=False)
        ctx.subscribe(T.JOINT_STATES, self._joints)
        ctx.subscribe(T.DIAGNOSTICS, self._driver_status, wake=False)

    def _pressure(self, key: str) -> Any:
        def on_pressure(msg: Any) -> None:
            self._parts[key] = (m.stamp_ns(msg), float(msg.fluid_pressure))

        return on_pressure

    def _driver_status(self, msg: Any) -> None:
        """The driver's status, and its answer to the arm request (``null``)."""
        for status in msg.status:
            if status.name not in (_DRIVER, ARM_ANSWER):
                continue
            self.driver_says = str(status.message)
            if status.name != ARM_ANSWER or not self._arm_sent or self._armed_at is not None:
                continue
            assert self.ctx is not None
            if self.driver_says == ARMED:
                self._armed_at = self.ctx.monotonic_ns()
            elif self.driver_says.startswith("refused") and not self.done:
                self._end(f"the valve did not arm: {self.driver_says}")

    def _joints(self, msg: Any) -> None:
        assert self.ctx is not None
        stamp = m.stamp_ns(msg)
        cap, rod = self._parts.get("cap"), self._parts.get("rod")
        if self.done or cap is None or rod is None or cap[0] != stamp or rod[0] != stamp:
            return
        piston, joint, pendulum = (float(x) for x in msg.position[:3])
        if self._t0 is None:
            self._t0 = stamp
        t_s = (stamp - self._t0) * 1e-9
        if self.params["step"] == "sensors":
            self._sensors(t_s, (cap[1], rod[1], piston, joint, pendulum))
        else:
            self._null(stamp, cap[1] - rod[1])

    # --- sensors --------------------------------------------------------------------------
    def _sensors(self, t_s: float, row: tuple[float, ...]) -> None:
        p = self.params
        if t_s < p["settle_s"]:
            self.state = "settling"
            return
        self.state = "averaging the readings"
        self._rows.append(row)
        if t_s >= p["settle_s"] + p["average_s"]:
            self._finish_sensors()

    def _finish_sensors(self) -> None:
        p = self.params
        cols = list(zip(*self._rows, strict=True))
        mean = [statistics.fmean(c) for c in cols]
        std = [statistics.pstdev(c) for c in cols]
        deg = math.degrees
        checks = (
            # (name, sensor, index, true value, offset limit, noise limit, shown as)
            ("cap_pressure_offset_pa", "p+ (cap) pressure", 0, 0.0, p["max_pressure_offset_pa"],
             p["max_pressure_noise_pa"], lambda x: f"{x / 1e6:.4f} MPa"),
            ("rod_pressure_offset_pa", "p- (rod) pressure", 1, 0.0, p["max_pressure_offset_pa"],
             p["max_pressure_noise_pa"], lambda x: f"{x / 1e6:.4f} MPa"),
            ("piston_offset_m", "piston position", 2, p["reference_piston_m"],
             p["max_piston_offset_m"], p["max_piston_noise_m"], lambda x: f"{x * 1e3:.3f} mm"),
            ("joint_offset_rad", "joint encoder", 3, p["reference_joint_rad"],
             math.radians(p["max_angle_offset_deg"]), math.radians(p["max_angle_noise_deg"]),
             lambda x: f"{deg(x):.3f} deg"),
            ("pendulum_offset_rad", "pendulum encoder", 4, p["reference_pendulum_rad"],
             math.radians(p["max_angle_offset_deg"]), math.radians(p["max_angle_noise_deg"]),
             lambda x: f"{deg(x):.3f} deg"),
        )  # fmt: skip
        errors = []
        for name, sensor, i, truth, limit, noise, shown in checks:
            offset = mean[i] - truth
            self.result[name] = offset
            self.report[name.replace("_offset", "_noise")] = std[i]
            if std[i] > noise:
                errors.append(
                    f"{sensor} not steady: it varies by {shown(std[i])} (1 sigma, at most "
                    f"{shown(noise)}): is the rig at rest, pinned, the pump off?"
                )
            elif abs(offset) > limit:
                errors.append(
                    f"{sensor} reads {shown(mean[i])} where {shown(truth)} is expected: offset "
                    f"{shown(offset)} beyond the plausible +-{shown(limit)} (pump off and lines "
                    "vented? joint pinned, pendulum in its jig? the right sensor wired?)"
                )
        self._end("; ".join(errors))

    # --- null -----------------------------------------------------------------------------
    def _setpoint(self, t_s: float) -> float | None:
        """The sweep: 0 -> -A in a quarter, -A -> +A (up), +A -> -A (down), -A -> 0 in a
        quarter of one way's time; None when it is over."""
        a, way = self.params["null_sweep_m"], self.params["null_sweep_s"]
        legs = ((0.25 * way, 0.0, -a), (way, -a, a), (way, a, -a), (0.25 * way, -a, 0.0))
        for length, start, end in legs:
            if t_s < length:
                return start + (end - start) * t_s / length
            t_s -= length
        return None

    def _null(self, stamp: int, load_pa: float) -> None:
        assert self.ctx is not None
        p = self.params
        if not self._arm_sent:
            self._arm.publish(m.empty_msg())  # one request: the driver grants or refuses it
            self._arm_sent = True
            self._arm_asked = self.ctx.monotonic_ns()
            self.state = "arming"
        if self._armed_at is None:
            if self.ctx.monotonic_ns() - self._arm_asked > p["arm_timeout_s"] * 1e9:
                self._end(f"the valve did not arm: the driver says {self.driver_says!r}")
            self._cmd.publish(valve_command(stamp, 0.0))
            return
        t_s = (self.ctx.monotonic_ns() - self._armed_at) * 1e-9 - p["settle_s"]
        u = 0.0 if t_s < 0 else self._setpoint(t_s)
        if u is None:
            self._finish_null()
            self._cmd.publish(valve_stop(stamp, "calibration done"))
            return
        self.state = "settling" if t_s < 0 else "sweeping the spool"
        if t_s >= 0:
            self._sweep.append((t_s, u, load_pa))
        self._cmd.publish(valve_command(stamp, u))

    def _finish_null(self) -> None:
        p = self.params
        way, near = p["null_sweep_s"], 0.3 * p["supply_pressure_pa"]
        crossings = []
        for name, lo, hi in (("up", 0.25 * way, 1.25 * way), ("down", 1.25 * way, 2.25 * way)):
            pts = [(u, y) for t, u, y in self._sweep if lo <= t < hi and abs(y) < near]
            if len(pts) < 5:
                self._end(
                    f"the load pressure did not cross zero on the way {name} within "
                    f"+-{p['null_sweep_m'] * 1e6:g} um of setpoint ({len(pts)} samples near "
                    "zero): the null lies beyond the sweep, or the pump is off or the piston "
                    "not pinned"
                )
                return
            # u = a + b y through the samples near the crossing: a is u at y = 0
            us, ys = zip(*pts, strict=True)
            crossings.append(statistics.linear_regression(ys, us).intercept)
        up, down = crossings
        null = 0.5 * (up + down)
        self.result["valve_null_m"] = null
        self.report["valve_null_up_m"], self.report["valve_null_down_m"] = up, down
        limit = p["max_valve_null_m"]
        self._end(
            ""
            if abs(null) <= limit
            else f"valve null {null * 1e6:.2f} um beyond the plausible +-{limit * 1e6:g} um "
            f"({abs(null) / p['spool_limit_m']:.0%} of the travel): a valve that needs service?"
        )

    def _end(self, error: str) -> None:
        self.error = error
        self.done = True
        self.state = f"failed: {error}" if error else "done"
        level = m.ERROR if error else m.OK
        assert self.ctx is not None
        self._diag.publish(
            m.diagnostic_array(
                self.ctx.now_ns(),
                [(level, self.NAME, self.state, {k: f"{v:.6g}" for k, v in self.result.items()})],
            )
        )

    def tick(self) -> None:
        """Everything happens on the samples."""

    def summary(self) -> dict[str, Any]:
        return {
            "calibration_step": self.params["step"],
            "calibration_result": dict(self.result),
            "calibration_report": dict(self.report),
            "calibration_error": self.error,
        }
