"""Read one subscription directly, without an executor, for the lockstep hot path.

Why: a ``SingleThreadedExecutor.spin_once`` rebuilds its wait set from every entity of the node on each
call. On the lockstep path (one message in, one out, per env step) that overhead is a large share of the
round trip (2 loaded AVX-512 cores: ~420 µs median ping-pong with the executor, ~250 µs waiting
directly). So the command subscription (sim) and the step subscription (client) are waited on directly, the
way ``rclpy.wait_for_message`` does it, while an ordinary executor serves everything else.

The subscription belongs to a callback group that no executor may execute (:class:`DirectCallbackGroup`),
so an executor spinning the same node never takes its messages.
"""

from __future__ import annotations

from typing import Any, Generic, TypeVar

from rclpy.callback_groups import CallbackGroup
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile

from pher_msgs_py.drops import DropCounters

MessageT = TypeVar("MessageT")


class DirectCallbackGroup(CallbackGroup):
    """A callback group whose entities no executor ever waits on or executes."""

    def can_execute(self, entity: Any) -> bool:
        return False

    def beginning_execution(self, entity: Any) -> bool:
        return False

    def ending_execution(self, entity: Any) -> None:
        return None


def _never_called(_message: Any) -> None:  # pragma: no cover - the group forbids execution
    raise AssertionError("a DirectReader subscription is never executed by an executor")


class DirectReader(Generic[MessageT]):
    """Blocking ``wait`` and non-blocking ``take`` on one subscription, plus a thread-safe ``wake``."""

    def __init__(
        self, node: Node, message_type: type[MessageT], topic: str, qos: QoSProfile, raw: bool = False
    ) -> None:
        """``raw``: ``take`` returns the serialized CDR bytes instead of a message."""
        self._group = DirectCallbackGroup()
        self.raw = raw
        self.subscription = node.create_subscription(
            message_type, topic, _never_called, qos, callback_group=self._group, raw=raw
        )
        self._guard = node.create_guard_condition(lambda: None, callback_group=self._group)
        self._wait_set = _rclpy.WaitSet(1, 1, 0, 0, 0, 0, node.context.handle)
        self._message_type = message_type
        self.topic = topic
        self.drops = DropCounters()
        """Messages never taken, from the publication sequence numbers (:mod:`pher_msgs_py.drops`). The rmw's
        message_lost event is not read here (no executor serves this subscription; rmw_fastrtps does not
        report keep_last overwrites through it anyway)."""

    def wait(self, timeout_s: float | None) -> bool:
        """Block until a message may be ready, ``wake()`` is called, or ``timeout_s`` passes (None: forever)."""
        wait_set = self._wait_set
        wait_set.clear_entities()
        wait_set.add_subscription(self.subscription.handle)
        wait_set.add_guard_condition(self._guard.handle)
        wait_set.wait(-1 if timeout_s is None else max(0, int(timeout_s * 1e9)))
        return bool(wait_set.get_ready_entities("subscription"))

    def take(self) -> Any:
        """The next queued message (bytes if ``raw``), or None."""
        taken = self.subscription.handle.take_message(self._message_type, self.raw)
        if taken is None:
            return None
        self.drops.observe(self.topic, taken[1])
        return taken[0]

    def wake(self) -> None:
        """Make a concurrent ``wait`` return now (callable from any thread)."""
        self._guard.trigger()
