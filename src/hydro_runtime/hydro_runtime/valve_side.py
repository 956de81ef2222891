"""The valve side, written once: the node that owns the safe state of the valve.

Whichever hardware back end drives the valve (the SIL plant, or the CANopen valve and
sensors through the CAN driver), this node holds what they share, as ros2_control splits a
hardware component from the controllers: the :class:`~hydro_runtime.safety.ValveGuard`,
the valve command and stop parsing (a command without a position is the servo's explicit
stop, its reason in the frame id), the e-stop and its reset, the operator's arm request,
the sensor sample's three topics and the command latency. A back end subclasses it with
:meth:`ValveSide.on_command` (a command was taken) and its own tick.

With ``latch_file`` the latch outlives the process: written (atomically, synced) when the
guard latches, removed by the reset that releases it; a node that starts while the file
holds a latch comes up latched with its reason, and only a reset releases it (so
``arm_on_start`` never arms past it).
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from hydro_model.paramspec import ParamSpec

from . import topics as T
from .lifecycle import serve_lifecycle
from .messages import typestore
from .node import Context, Node
from .safety import ValveGuard
from .sensor_topics import SensorPublisher
from .services import ESTOP_RESET_SERVICE, ESTOP_SERVICE
from .stats import Histogram
from .valve_command import parse_valve_command

__all__ = [
    "ARMING_NODE",
    "DEADMAN_SPEC",
    "LATCH_SPEC",
    "UNDER_WAY",
    "VALVE_SIDE_NODES",
    "LatchFile",
    "ValveSide",
]

LATCH_SPEC = ParamSpec(
    "latch_file",
    "str",
    "",
    "file that keeps a latched safe state across restarts of the node ('': in memory only)",
    default="",
)
DEADMAN_SPEC = ParamSpec(
    "operator_heartbeat_timeout_s",
    "float",
    "s",
    "the operator's dead-man: once /rig/operator_heartbeat has come, its silence for this "
    "long latches the e-stop (0: no dead-man)",
    0.0,
    60.0,
    default=0.0,
)
#: how a reset answer that is still under way begins (the valve resets its own fault first)
UNDER_WAY = "under way: "
#: the valve side that arms (its lifecycle ``activate``): the CAN driver's NAME
ARMING_NODE = "can_driver"
#: the nodes that drive the valve (their NAMEs): the SIL plant, the CAN driver
VALVE_SIDE_NODES = ("plant_sim", ARMING_NODE)
#: how a latch read back at start is told apart
_RESTORED = " (latched before a restart)"


class LatchFile:
    """A latched safe state on disk (``path`` "": none kept)."""

    def __init__(self, path: str) -> None:
        self.path = Path(path).expanduser() if path else None

    def read(self) -> str:
        """The latch's reason, "" when none is kept (an unreadable file is a latch too)."""
        if self.path is None or not self.path.exists():
            return ""
        try:
            return str(json.loads(self.path.read_text())["latched"]) or "latched"
        except (OSError, ValueError, KeyError, TypeError) as exc:
            return f"unreadable latch file {self.path} ({type(exc).__name__})"

    def write(self, why: str) -> None:
        """Keep ``why`` (``""``: remove the file)."""
        if self.path is None:
            return
        if not why:
            self.path.unlink(missing_ok=True)
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + ".tmp")
        text = json.dumps({"latched": why.removesuffix(_RESTORED), "at_unix_s": time.time()})
        with tmp.open("w") as fh:
            fh.write(text + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, self.path)


class ValveSide(Node):
    """Base of the nodes that drive the valve (``plant_sim``, ``can_driver``)."""

    #: the back end arms the valve on the operator's ``/rig/arm`` (the SIL plant needs none)
    ARMS = False

    def __init__(self, params: Mapping[str, Any], limit_m: float) -> None:
        super().__init__(params)
        p = self.params
        self.limit_m = limit_m
        self.latch_file = LatchFile(str(p.get("latch_file", "")))
        self.guard = ValveGuard(
            limit_m,
            p["safe_spool_m"],
            round(p["command_timeout_s"] * 1e9),
            on_latch=self._on_latch,
        )
        self._latency = Histogram()  # sample stamp -> command arrival [ns]
        self.malformed = 0  # commands that could not be read
        #: every latch of the run: (ROS time [ns], why), for the run's verdict
        self.latches: list[tuple[int, str]] = []
        self._deadman_ns = round(float(p.get("operator_heartbeat_timeout_s", 0.0)) * 1e9)
        self._operator_seen_ns: int | None = None  # the operator's last heartbeat

    def _on_latch(self, why: str) -> None:
        """A latch (or its release, ``""``): kept on disk, and in :attr:`latches`."""
        self.latch_file.write(why)
        if why and self.ctx is not None and len(self.latches) < 100:
            self.latches.append((self.ctx.now_ns(), why))

    def setup(self, ctx: Context) -> None:
        kept = self.latch_file.read()
        if kept:  # it went down latched: it comes up latched
            self.guard.fault(kept + _RESTORED)
            ctx.log("warn", f"latched before a restart: {kept} ({self.latch_file.path})")
        self._sensors = SensorPublisher(ctx)
        self._pub_diag = ctx.publisher(T.DIAGNOSTICS)
        ctx.subscribe(T.VALVE_COMMAND, self._on_command, on_malformed=self._malformed_command)
        ctx.subscribe(T.ESTOP, self._on_estop)
        ctx.subscribe(T.ESTOP_RESET, self._on_reset)
        if self.ARMS:
            ctx.subscribe(T.ARM, self._on_arm)
        if self._deadman_ns:
            ctx.subscribe(T.OPERATOR_HEARTBEAT, self._on_operator_heartbeat, wake=False)
        trigger = typestore().types[ESTOP_SERVICE.response_type]
        ctx.service(ESTOP_SERVICE, lambda _: trigger(success=True, message=self.estop_called()))
        ctx.service(ESTOP_RESET_SERVICE, lambda _: trigger(*self.reset_called()))
        if self.ARMS:
            serve_lifecycle(ctx.service, self, ctx.log)

    def _on_operator_heartbeat(self, msg: Any) -> None:
        del msg
        assert self.ctx is not None
        self._operator_seen_ns = self.ctx.monotonic_ns()

    def watch_operator(self, now_ns: int) -> None:
        """The dead-man, each cycle: the operator's heartbeat silent for longer than
        ``operator_heartbeat_timeout_s`` latches the e-stop, until a reset; it watches
        again from the next heartbeat."""
        seen = self._operator_seen_ns
        if self._deadman_ns and seen is not None and now_ns - seen > self._deadman_ns:
            self._operator_seen_ns = None  # latched once; watched again from the next one
            self.guard.fault(
                f"operator heartbeat lost (no {T.OPERATOR_HEARTBEAT.name} for "
                f"{self._deadman_ns / 1e9:g} s): e-stop latched"
            )
            self.on_guard_change()

    # --- inputs --------------------------------------------------------------------------
    def _on_command(self, msg: Any) -> None:
        assert self.ctx is not None
        try:
            cmd = parse_valve_command(msg)
        except (AttributeError, TypeError, ValueError) as exc:
            self.malformed += 1
            self.guard.stop(f"malformed command ({type(exc).__name__})")
            self.on_stop()
            return
        if cmd.spool_m is None:  # an explicit stop from the servo
            self.guard.stop(cmd.why or "no position")
            self.on_stop()
            return
        now = self.ctx.now_ns()
        taken = self.guard.command(cmd.spool_m, cmd.stamp_ns, self.ctx.monotonic_ns(), now)
        self._latency.add(now - cmd.stamp_ns)
        self.on_command(taken)

    def _malformed_command(self, exc: Exception) -> None:
        """A ``/valve/command`` sample that does not decode: counted, the valve safe now."""
        self.malformed += 1
        self.guard.stop(f"malformed command sample ({type(exc).__name__})")
        self.on_stop()

    def on_command(self, taken: bool) -> None:
        """A valve command was handled by the guard; ``taken``: it may drive the valve."""

    def on_stop(self) -> None:
        """The servo's explicit stop (or an unreadable command): the guard is safe now."""

    def _on_estop(self, msg: Any) -> None:
        self.guard.estop(bool(msg.data))
        self.on_guard_change()

    def _on_reset(self, msg: Any) -> None:
        del msg
        self.reset_requested()

    def reset_requested(self) -> str:
        """``/rig/estop_reset``: release the latch (refused while the e-stop is held);
        ``""`` when released, else why not (or what is still under way)."""
        refused = self.guard.reset()
        if refused and self.ctx is not None:
            self.ctx.log("warn", refused)
        self.on_guard_change()
        return refused

    def estop_called(self) -> str:
        """The e-stop service, a source of its own: latches; the state reached."""
        before = self.guard.latched
        self.guard.fault(f"e-stop: the {ESTOP_SERVICE.name} service was called")
        self.on_guard_change()
        since = " (before the call)" if before else ""
        return f"latched: {self.guard.latched}{since}; the valve is safe"

    def reset_called(self) -> tuple[bool, str]:
        """The reset service: (released, the state reached or why not)."""
        if not self.guard.latched:
            return True, "not latched" + ("; the valve is disarmed" if self.ARMS else "")
        refused = self.reset_requested()
        if refused or self.guard.latched:
            return False, refused or f"still latched: {self.guard.latched}"
        return True, "latch released; the valve is disarmed" + (
            " (activate to arm)" if self.ARMS else ""
        )

    def _on_arm(self, msg: Any) -> None:
        del msg
        self.request_arm()

    def on_guard_change(self) -> None:
        """The e-stop or its reset changed the guard."""

    def request_arm(self, quiet: bool = False) -> bool:
        """The operator asked to arm (``/rig/arm``): granted or not."""
        del quiet
        return False

    # --- outputs -------------------------------------------------------------------------
    def publish_sample(
        self, t_ns: int, cap_pa: float, rod_pa: float, positions: Sequence[float]
    ) -> None:
        """One sensor sample stamped ``t_ns`` (positions: piston, joint, pendulum, spool)."""
        self._sensors.publish(t_ns, cap_pa, rod_pa, positions)

    def side_summary(self) -> dict[str, Any]:
        """What every valve side counts: sample stamp to command arrival, percentiles
        [us], and the run's latches (ROS time [ns], why)."""
        return {
            **self._latency.summary_us("latency"),
            "latches": [{"t_ns": t, "why": why} for t, why in self.latches],
        }

    @staticmethod
    def finite(*values: float) -> bool:
        """Every value a finite number."""
        return all(math.isfinite(v) for v in values)
