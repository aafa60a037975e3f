"""ROS graph helpers shared by the tools and run_stack's own node: node setup, topic discovery, QoS matching
publishers."""

from __future__ import annotations

import signal
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from types import FrameType

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.topic_endpoint_info import TopicEndpointInfo
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

from pher_msgs_py.ros_env import ensure_ros_isolation


class ToolError(Exception):
    """A user-facing failure: printed as one line, exit status 1."""


class Stop:
    """Set by SIGINT / SIGTERM; the tools' spin loops poll it and finish cleanly."""

    def __init__(self) -> None:
        self.signals: list[int] = []
        """The signals received, in order."""

    @property
    def requested(self) -> bool:
        return bool(self.signals)

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        self.signals.append(signum)


@contextmanager
def tool_node(name: str, parameter_services: bool = False) -> Iterator[tuple[Node, SingleThreadedExecutor, Stop]]:
    """An rclpy node in its own context, with SIGINT/SIGTERM turned into :class:`Stop` instead of raising.

    The discovery range defaults to LOCALHOST (:func:`~pher_msgs_py.ros_env.ensure_ros_isolation`; set the
    variables before to choose another). On exit the executor, node and context are shut down and the previous
    signal handlers restored."""
    ensure_ros_isolation()
    stop = Stop()
    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(name, context=context, start_parameter_services=parameter_services)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield node, executor, stop
    finally:
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def spin_for(executor: SingleThreadedExecutor, seconds: float, stop: Stop) -> None:
    deadline = time.monotonic() + seconds
    while not stop.requested and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=min(0.05, max(0.0, deadline - time.monotonic())))


def topic_types(node: Node) -> dict[str, list[str]]:
    return dict(node.get_topic_names_and_types())


def wait_for_topic(node: Node, executor: SingleThreadedExecutor, topic: str, timeout: float, stop: Stop) -> str:
    """The topic's type, once it shows up in the graph; :class:`ToolError` after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while True:
        types = topic_types(node).get(topic)
        if types:
            if len(types) > 1:
                raise ToolError(f"topic {topic} has several types {types}; pass --type")
            return types[0]
        if stop.requested or time.monotonic() >= deadline:
            known = sorted(topic_types(node))
            raise ToolError(
                f"topic {topic} not found within {timeout:g} s (no publisher or subscriber); known topics: {known}"
            )
        executor.spin_once(timeout_sec=0.05)


def matching_qos(publishers: Sequence[TopicEndpointInfo], depth: int) -> QoSProfile:
    """A subscription QoS compatible with every discovered publisher (the rule ros2cli and rosbag2 use).

    Reliable only if every publisher is reliable (a reliable reader never matches a best-effort writer);
    transient_local only if every publisher is (so late joiners get latched samples); no publishers: the
    defaults (reliable, volatile), which match a reliable writer that shows up later.
    """
    reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers)
    latched = bool(publishers) and all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def _qos_time(nanoseconds: int) -> QosTime:
    seconds, nanos = divmod(int(nanoseconds), 1_000_000_000)
    return QosTime(seconds, nanos)


def to_rosbags_qos(profile: QoSProfile) -> Qos:
    """An rclpy QoS profile as rosbags writes it into ``offered_qos_profiles``."""
    return Qos(
        history=QosHistory(int(profile.history)),
        depth=int(profile.depth),
        reliability=QosReliability(int(profile.reliability)),
        durability=QosDurability(int(profile.durability)),
        deadline=_qos_time(profile.deadline.nanoseconds),
        lifespan=_qos_time(profile.lifespan.nanoseconds),
        liveliness=QosLiveliness(int(profile.liveliness)),
        liveliness_lease_duration=_qos_time(profile.liveliness_lease_duration.nanoseconds),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def describe_qos(profile: QoSProfile) -> list[str]:
    def name(value: object) -> str:
        return getattr(value, "name", str(value))

    return [
        f"Reliability: {name(profile.reliability)}",
        f"History (Depth): {name(profile.history)} ({profile.depth})",
        f"Durability: {name(profile.durability)}",
        f"Lifespan: {profile.lifespan.nanoseconds} nanoseconds",
        f"Deadline: {profile.deadline.nanoseconds} nanoseconds",
        f"Liveliness: {name(profile.liveliness)}",
        f"Liveliness lease duration: {profile.liveliness_lease_duration.nanoseconds} nanoseconds",
    ]
