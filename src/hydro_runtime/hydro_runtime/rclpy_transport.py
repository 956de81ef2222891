"""Thin rclpy adapter: the same node classes on a ROS 2 node (used when rclpy imports).

Messages cross as serialized CDR (rclpy publishes ``bytes`` and delivers ``raw=True``), so
the node classes keep using the rosbags message objects they use everywhere else. Parameters
come from ``--ros-args --params-file`` through ROS and are validated by the node's specs.
This module cannot run on the development machines (no ROS 2 there); the packaging tests
check that it compiles and that everything it names exists.
"""

from __future__ import annotations

import importlib
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

from hydro_model.paramspec import ParamError, validate_values

from .cdr import encoder_for
from .messages import deserialize
from .node import Node
from .topics import Topic

__all__ = ["run_rclpy"]


def _ros_type(msgtype: str) -> Any:
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def _ros_qos(topic: Topic) -> Any:
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    q = topic.qos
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
        self._pub = pub
        self._encode = encoder_for(topic.msgtype)

    def publish(self, msg: Any) -> None:
        self._pub.publish(self._encode(msg))


class _RclpyContext:
    def __init__(self, ros_node: Any) -> None:
        self.ros = ros_node

    def now_ns(self) -> int:
        return int(self.ros.get_clock().now().nanoseconds)

    def monotonic_ns(self) -> int:
        return time.monotonic_ns()

    def publisher(self, topic: Topic) -> _Pub:
        pub = self.ros.create_publisher(_ros_type(topic.msgtype), topic.name, _ros_qos(topic))
        return _Pub(pub, topic)

    def subscribe(self, topic: Topic, callback: Callable[[Any], None], wake: bool = True) -> None:
        del wake
        msgtype = topic.msgtype
        self.ros.create_subscription(
            _ros_type(msgtype),
            topic.name,
            lambda data: callback(deserialize(data, msgtype)),
            _ros_qos(topic),
            raw=True,
        )

    def subscribe_raw(
        self,
        topic: Topic,
        callback: Callable[[bytes, int], None],
        wake: bool = True,
        depth: int | None = None,
    ) -> None:
        del wake, depth
        self.ros.create_subscription(
            _ros_type(topic.msgtype),
            topic.name,
            lambda data: callback(bytes(data), self.now_ns()),
            _ros_qos(topic),
            raw=True,
        )

    def log(self, level: str, text: str) -> None:
        getattr(self.ros.get_logger(), {"warn": "warning"}.get(level, level))(text)


def run_rclpy(cls: type[Node], argv: Sequence[str]) -> int:
    """Run ``cls`` as a ROS 2 node named ``cls.NAME`` (remappable with ``-r __node:=``)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    rclpy.init(args=["hydro", *argv])
    ros = rclpy.create_node(cls.NAME, automatically_declare_parameters_from_overrides=True)
    try:
        values = {
            p.name: p.value
            for p in ros._parameters.values()
            if p.name in {s.name for s in cls.SPECS}
        }
        params = validate_values(values, cls.SPECS, f"node {ros.get_fully_qualified_name()}")
        node = cls(params)
    except (ParamError, ValueError) as exc:
        print(f"{cls.NAME}: {exc}", file=sys.stderr)
        ros.destroy_node()
        rclpy.try_shutdown()
        return 2
    node.attach(_RclpyContext(ros))
    ros.create_timer(node.period_ns * node.TICK_DIVIDER / 1e9, node.tick)
    try:
        rclpy.spin(ros)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.shutdown()
        ros.destroy_node()
        rclpy.try_shutdown()
    return 0
