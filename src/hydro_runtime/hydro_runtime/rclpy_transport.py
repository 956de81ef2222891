"""rclpy transport: the same node classes on a ROS 2 node, a peer of the DDS transport.

Messages cross as serialized CDR (rclpy publishes ``bytes`` and delivers ``raw=True``), so
the node classes keep using the message objects they use everywhere else and the fast
codecs of :mod:`hydro_runtime.cdr`. Parameters are resolved from the command line by the
same loader as on the DDS transport (:func:`~hydro_runtime.entry.resolve_params`) and
declared read-only on the ROS node, so ``ros2 param get /force_servo servo`` shows what the
node runs with. SIGINT and SIGTERM (``ros2 launch`` sends both, the terminal a second
SIGINT) stop the loop once; the node then shuts down with further signals ignored.
"""

from __future__ import annotations

import importlib
import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

from hydro_model.paramspec import ParamError, ParamSpec

from .cdr import delivering, encoder_for
from .entry import RosArgs, parse_wait_spec, resolve_params, write_stats
from .loop_stats import LoopStats
from .messages import deserialize, serialize
from .node import Node, linger
from .params_file import node_fqn
from .process_policy import apply_process_policy, process_settings
from .services import Service
from .supervision import ParentWatch
from .topics import Topic

__all__ = ["RclpyContext", "run_rclpy"]


def _ros_type(msgtype: str) -> Any:
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def _ros_qos(topic: Topic, depth: int | None = None, best_effort: bool = False) -> Any:
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    q = topic.qos.for_reader(depth, best_effort)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=q.depth,
        reliability=ReliabilityPolicy.RELIABLE if q.reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL
        if q.transient_local
        else DurabilityPolicy.VOLATILE,
    )


class _Pub:
    def __init__(self, pub: Any, topic: Topic) -> None:
        self.topic = topic
        self.pub = pub
        self._encode = encoder_for(topic.msgtype)

    def publish(self, msg: Any) -> None:
        self.pub.publish(self._encode(msg))


class RclpyContext:
    """The node :class:`~hydro_runtime.node.Context` on an rclpy node."""

    #: the recorder writes its bag from a thread, off the executor
    wants_writer_thread = True
    #: the node's topics are on a network (see the DDS transport's Member)
    on_network = True

    def __init__(self, ros_node: Any) -> None:
        self.ros = ros_node
        self.publishers: dict[str, _Pub] = {}
        self.subscriptions: dict[str, Any] = {}
        #: (subscription, raw-bytes callback, wakes the loop)
        self.entries: list[tuple[Any, Callable[[bytes], None], bool]] = []
        self.stats = LoopStats()  # the loop's timing and the samples that did not decode
        self.received = 0  # messages taken (a lingering stop watches it)

    def _add(self, topic: Topic, on_bytes: Callable[[bytes], None], wake: bool, qos: Any) -> None:
        def counted(data: bytes) -> None:
            self.received += 1
            on_bytes(data)

        sub = self.ros.create_subscription(
            _ros_type(topic.msgtype), topic.name, counted, qos, raw=True
        )
        self.subscriptions[topic.name] = sub
        self.entries.append((sub, on_bytes, wake))

    def now_ns(self) -> int:
        return time.time_ns()

    def monotonic_ns(self) -> int:
        return time.monotonic_ns()

    def publisher(self, topic: Topic) -> _Pub:
        pub = _Pub(
            self.ros.create_publisher(_ros_type(topic.msgtype), topic.name, _ros_qos(topic)),
            topic,
        )
        self.publishers[topic.name] = pub
        return pub

    def subscribe(
        self,
        topic: Topic,
        callback: Callable[[Any], None],
        wake: bool = True,
        on_malformed: Callable[[Exception], None] | None = None,
        max_age_s: float | None = None,
    ) -> None:
        del max_age_s  # rclpy hands over one message at a time: the node skips what is old
        bad = self.stats.malformed_handler(topic.name, self.log, on_malformed)
        self._add(topic, delivering(topic.msgtype, callback, bad), wake, _ros_qos(topic))

    def subscribe_raw(
        self,
        topic: Topic,
        callback: Callable[[bytes, int], None],
        wake: bool = True,
        depth: int | None = None,
        best_effort: bool = False,
    ) -> None:
        """Deliver ``(cdr_bytes, receive_time_ns)``; ``depth`` overrides the history depth;
        ``best_effort``: an observer's reader (latched topics stay reliable)."""
        self._add(
            topic,
            lambda data: callback(bytes(data), time.time_ns()),
            wake,
            _ros_qos(topic, depth, best_effort),
        )

    def service(self, service: Service, handler: Callable[[Any], Any]) -> None:
        """A service of the ROS node; the request and response cross as CDR, so ``handler``
        sees the message objects it sees on every transport."""
        from rclpy.serialization import deserialize_message, serialize_message

        srv = _ros_type(service.srvtype)

        def serve(request: Any, response: Any) -> Any:
            del response
            req = deserialize(serialize_message(request), service.request_type)
            return deserialize_message(serialize(handler(req), service.response_type), srv.Response)

        self.ros.create_service(srv, f"~/{service.name}", serve)

    def log(self, level: str, text: str) -> None:
        # one call site per severity: rclpy keys a logger's severity by its caller's line
        # and raises when one line logs at two ("Logger severity cannot be changed")
        logger = self.ros.get_logger()
        if level == "error":
            logger.error(text)
        elif level == "warn":
            logger.warning(text)
        elif level == "debug":
            logger.debug(text)
        else:
            logger.info(text)

    def matched(self) -> dict[str, int]:
        """Matched peers per endpoint, as the DDS transport reports them."""
        out = {f"w:{t}": int(p.pub.get_subscription_count()) for t, p in self.publishers.items()}
        out.update({f"r:{t}": int(self.ros.count_publishers(t)) for t in self.subscriptions})
        return out


def _descriptor(spec: ParamSpec) -> Any:
    from rcl_interfaces.msg import ParameterDescriptor

    return ParameterDescriptor(
        description=spec.described(),
        additional_constraints=spec.allowed(),
        read_only=not spec.tunable,
    )


def _declare(ros: Any, specs: Sequence[ParamSpec], params: dict[str, Any]) -> None:
    from rclpy.parameter import Parameter

    for spec in specs:
        value = params[spec.name]
        if spec.kind == "float_list":
            value = [float(v) for v in value]
        elif spec.kind == "str_list" and not value:
            value = Parameter.Type.STRING_ARRAY  # empty: declared by its type (rclpy would
            # take an empty list for a byte array)
        ros.declare_parameter(spec.name, value, _descriptor(spec), ignore_override=True)


def _retuning(node: Node) -> Callable[[list[Any]], Any]:
    """``ros2 param set`` on a tunable parameter: :meth:`Node.retune` takes it (all of one
    call or none); the read-only ones rclpy refuses itself."""
    from rcl_interfaces.msg import SetParametersResult

    def on_set(parameters: list[Any]) -> Any:
        changes = {
            p.name: list(p.value) if isinstance(p.value, list | tuple) or hasattr(p.value, "tolist")
            else p.value
            for p in parameters
        }  # fmt: skip
        why = node.retune(changes)
        return SetParametersResult(successful=not why, reason=why)

    return on_set


def run_rclpy(cls: type[Node], ros_args: RosArgs, argv: Sequence[str]) -> int:
    """Run ``cls`` as a ROS 2 node named ``cls.NAME`` (remappable with ``-r __node:=``);
    returns the exit code (2: bad parameters, 1: failed at start, 3: peers missing)."""
    name = ros_args.node_name or cls.NAME
    try:
        params = resolve_params(cls, ros_args)
        node = cls(params)
    except (ParamError, ValueError, FileNotFoundError) as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        return 2
    # before the middleware starts, so that its threads inherit the policy
    apply_process_policy(name, *process_settings([params]))

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    stop = {"flag": False}

    def on_signal(*_: Any) -> None:
        stop["flag"] = True

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    from .dds.config import apply_default_config

    apply_default_config()  # loopback only unless the user chose: before the middleware reads it
    rclpy.init(args=["hydro", *argv], signal_handler_options=SignalHandlerOptions.NO)
    ros = rclpy.create_node(cls.NAME)
    code = 0
    ctx = RclpyContext(ros)
    stats = ctx.stats
    try:
        fqn = ros.get_fully_qualified_name()
        if fqn != node_fqn(name, ros_args.namespace):  # rcl resolved it differently
            params = resolve_params(cls, ros_args, fqn)
            node = cls(params)
        _declare(ros, cls.SPECS, params)
        node.attach(ctx)
        node.announce(fqn)
        ros.add_on_set_parameters_callback(_retuning(node))
    except Exception as exc:
        print(f"{name}: cannot start: {type(exc).__name__}: {exc}", file=sys.stderr)
        _finish(ros, node, rclpy)
        return 1
    executor = SingleThreadedExecutor()
    executor.add_node(ros)
    wanted = parse_wait_spec(os.environ.get("HYDRO_WAIT", ""))
    timeout = float(os.environ.get("HYDRO_PEER_TIMEOUT_S", "20"))
    waited = time.monotonic()
    while wanted and not stop["flag"]:
        have = ctx.matched()
        if all(have.get(k, 0) >= n for k, n in wanted.items()):
            break
        if time.monotonic() - waited > timeout:
            print(
                f"{name}: peers not matched within {timeout:g} s: wanted {wanted}, have {have}",
                file=sys.stderr,
            )
            _finish(ros, node, rclpy)
            return 3
        executor.spin_once(timeout_sec=0.005)
    if wanted:
        have = ctx.matched()
        print(f"{name}: ready; matched {', '.join(f'{k}={have.get(k, 0)}' for k in wanted)}")
    else:
        print(f"{name}: ready", flush=True)
    sys.stdout.flush()
    period_ns = node.period_ns * node.TICK_DIVIDER
    run_for = os.environ.get("HYDRO_DURATION_S")
    try:
        _spin(executor, ctx, node, period_ns, float(run_for) if run_for else None, stats, stop)
    except Exception as exc:
        print(f"{name}: stopped by {type(exc).__name__}: {exc}", file=sys.stderr)
        code = 1
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
        try:
            node.publish_stats(stats.summary())
            linger(lambda: _spin_once_counted(executor, ctx), node.LINGER_S)
            executor.spin_once(timeout_sec=0.05)  # reliable delivery to the recorder
        except Exception as exc:
            print(f"{name}: statistics not published: {exc}", file=sys.stderr)
        executor.shutdown(timeout_sec=0.5)
        _finish(ros, node, rclpy)
        write_stats(cls.NAME, stats.summary(), node)
    return code


def _spin_once_counted(executor: Any, ctx: RclpyContext) -> int:
    """One executor round (at most 10 ms): the messages it delivered."""
    before = ctx.received
    executor.spin_once(timeout_sec=0.01)
    return ctx.received - before


def _spin(
    executor: Any,
    ctx: RclpyContext,
    node: Node,
    period_ns: int,
    duration_s: float | None,
    stats: LoopStats,
    stop: dict[str, bool],
) -> None:
    """Ticks on absolute deadlines of the monotonic clock, messages in between (as on the
    DDS transport: a late tick still runs, so a time-driven node keeps rate x duration
    samples; more than 100 periods behind, it skips ahead and counts the loss).

    The loop waits on one rcl wait set of the waking subscriptions and drains every
    subscription's queue after a wake; every 20 ms a wait set of the node's services
    (parameters) is polled and the executor runs only if a request waits. A per-callback
    executor costs ~100 us a message in Python, more than a 1 kHz node with four inputs can
    spend.
    """
    from contextlib import ExitStack

    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

    subs = [(sub.handle, sub.msg_type, cb) for sub, cb, _ in ctx.entries]
    waking = [sub.handle for sub, _, wake in ctx.entries if wake]
    start = time.monotonic_ns()
    end = start + round(duration_s * 1e9) if duration_s else None
    deadline = start
    services_due = start
    with ExitStack() as held:  # keep the handles alive while the loop uses them
        held.enter_context(ctx.ros.context.handle)
        for handle, _, _ in subs:
            held.enter_context(handle)
        ws = _rclpy.WaitSet(len(waking), 0, 0, 0, 0, 0, ctx.ros.context.handle)
        srv_handles = [srv.handle for srv in ctx.ros.services]
        for handle in srv_handles:
            held.enter_context(handle)
        srv_ws = _rclpy.WaitSet(0, 0, 0, 0, len(srv_handles), 0, ctx.ros.context.handle)

        def drain() -> None:
            for handle, msg_type, cb in subs:
                for _ in range(64):
                    taken = handle.take_message(msg_type, True)
                    if taken is None:
                        break
                    cb(taken[0])

        parent = ParentWatch()
        while not stop["flag"]:
            now = time.monotonic_ns()
            if parent.gone(now):
                parent.orphaned(node.NAME)
                break
            if now >= deadline:
                late = now - deadline
                stats.late(late)
                if late > 100 * period_ns:
                    skipped = late // period_ns
                    stats.skipped += int(skipped)
                    deadline += skipped * period_ns
                stats.jitter.add(now - deadline)
                node.tick()
                stats.ticks += 1
                deadline += period_ns
                if end is not None and deadline > end:
                    break  # every tick due up to the end ran (a backlog too)
                drain()
                continue
            if now >= services_due:
                # the executor only when a request waits: a spin_once costs ~0.6 ms and,
                # called every 20 ms, stalled the emulated rig's clock by ~30 ms p99
                srv_ws.clear_entities()
                for handle in srv_handles:
                    srv_ws.add_service(handle)
                srv_ws.wait(0)
                if srv_ws.get_ready_entities("service"):
                    executor.spin_once(timeout_sec=0.0)
                services_due = now + 20_000_000
            wait = deadline - now
            if wait > 50_000:
                if waking:
                    ws.clear_entities()
                    for handle in waking:
                        ws.add_subscription(handle)
                    ws.wait(wait - 30_000)
                else:  # nothing wakes this node: sleep to the tick
                    time.sleep((wait - 30_000) / 1e9)
            drain()


def _finish(ros: Any, node: Node, rclpy: Any) -> None:
    try:
        node.shutdown()
    finally:
        ros.destroy_node()
        rclpy.try_shutdown()
