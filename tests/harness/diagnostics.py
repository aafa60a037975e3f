"""What the nodes report on /diagnostics, as a test sees it: the events a test waits for instead of sleeping.

Every node's "dropped messages" status (:meth:`pher_msgs_py.drops.DropCounters.status`) carries, per topic, the
messages it never received and the messages its callbacks have taken (``"<topic> (received)"``); the
``hardware_id`` is the reporting process's pid. So "the recorder's callbacks have written every message" is
the event ``received(...) == sent``, and "the recorder has counted its gap" is ``dropped(...) > 0``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from pher_msgs_py.drops import DROPS_STATUS_SUFFIX

if TYPE_CHECKING:
    from rclpy.node import Node

RECEIVED_SUFFIX = " (received)"


class DropReports:
    """Subscribes ``node`` to /diagnostics and keeps each process's last drop report (and how many came)."""

    def __init__(self, node: Node) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        from pher_msgs_py.topics import DIAGNOSTICS_TOPIC

        self.latest: dict[tuple[str, str], dict[str, str]] = {}
        """``(node name, pid) → {key: value}`` of the last report."""
        self.reports: dict[tuple[str, str], int] = {}
        """``(node name, pid) → reports received``."""
        self.node = node
        self._subscription = node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_array, 100)

    def _on_array(self, message: Any) -> None:
        for status in message.status:
            if status.name.endswith(DROPS_STATUS_SUFFIX):
                key = (status.name.removesuffix(DROPS_STATUS_SUFFIX), status.hardware_id)
                self.latest[key] = {value.key: value.value for value in status.values}
                self.reports[key] = self.reports.get(key, 0) + 1

    def received(self, node_name: str, pid: int, topic: str) -> int:
        """Messages on ``topic`` the process's callbacks had taken at its last report (0 before any)."""
        return int(self.latest.get((node_name, str(pid)), {}).get(topic + RECEIVED_SUFFIX, 0))

    def dropped(self, node_name: str, pid: int, topic: str) -> int:
        """Messages on ``topic`` the process counted as never received at its last report (0 before any)."""
        return int(self.latest.get((node_name, str(pid)), {}).get(topic, 0))

    def count(self, node_name: str, pid: int) -> int:
        """How many reports the process has sent this node."""
        return self.reports.get((node_name, str(pid)), 0)
