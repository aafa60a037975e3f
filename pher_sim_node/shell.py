"""What both sim nodes share around their cores: the lockstep thread's life and the logging of outcomes.

A sim node (:class:`~pher_sim_node.node.SimNode`, one env; :class:`~pher_sim_node.batch_node.SimBatchNode`,
several) builds its cores, its topics, the command reader (:mod:`pher_sim_node.direct`) and the request queue
(:mod:`pher_sim_node.requests`); :class:`SimShell` runs them on the lockstep thread:

- ``run()`` publishes every env's current record, then loops until ``stop()``: lockstep (the node's own loop,
  since the single and the batched timeouts differ) or free-running (here: one tick of every env each
  ``1 / rate_hz`` s, commands and requests served in between);
- ``log_outcome`` logs a rejected command (warning) or an env failure (error), each throttled to once a second;
- ``publish_diagnostics`` publishes the node's ``/diagnostics`` statuses (each node says which).
"""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.publisher import Publisher
from std_msgs.msg import Float64MultiArray

from pher_sim_node.config import Mode, SimConfig
from pher_sim_node.direct import DirectReader
from pher_sim_node.outcomes import Outcome, OutcomeKind
from pher_sim_node.requests import RequestQueue

NODE_NAME = "pher_sim_node"
IDLE_WAIT_S = 1.0
NO_JOINT_STATES = "; no joint_states topic: the env has no MuJoCo model (unwrapped.model / data)"
"""Longest single wait of the lockstep thread when no deadline is pending (a wake-up per second at most)."""


class SimShell(ABC):
    """The lockstep thread of a sim node; subclasses set ``reader``, ``requests`` and ``diagnostics_pub`` in their
    ``__init__``."""

    reader: DirectReader[Float64MultiArray]
    requests: RequestQueue
    diagnostics_pub: Publisher

    def __init__(self, node: Node, config: SimConfig) -> None:
        self.node = node
        self.config = config
        self._stopping = threading.Event()

    def run(self) -> None:
        """The lockstep (or free-running) loop; returns after ``stop()``."""
        self._publish_current()
        if self.config.mode is Mode.FREE_RUNNING:
            self._run_free()
        else:
            self._run_lockstep()

    def stop(self) -> None:
        """Ask the loop to end (from any thread); it returns within one wait."""
        self._stopping.set()
        self.reader.wake()

    def _run_free(self) -> None:
        """Free-running: a tick every ``1 / rate_hz`` s; in between, requests and commands (held, not applied)."""
        period = 1.0 / self.config.rate_hz
        next_tick = time.monotonic() + period
        reader = self.reader
        while not self._stopping.is_set():
            reader.wait(max(0.0, next_tick - time.monotonic()))
            self.requests.serve()
            while (message := reader.take()) is not None:
                self._handle(message)
            now = time.monotonic()
            if now >= next_tick:
                self._tick()
                next_tick = max(next_tick + period, now)

    def log_outcome(self, sim_id: str, outcome: Outcome) -> None:
        """A rejected command as a warning, an env failure as an error (throttled); nothing for the others."""
        if outcome.kind is OutcomeKind.REJECTED:
            reject = outcome.reject.value if outcome.reject is not None else "error"
            self.node.get_logger().warning(
                f"rejected command for {sim_id} ({reject}): {outcome.detail}", throttle_duration_sec=1.0
            )
        elif outcome.kind is OutcomeKind.ABANDONED:
            self.node.get_logger().error(f"{sim_id}: {outcome.detail}", throttle_duration_sec=1.0)

    def publish_diagnostics(self, wait_acked_s: float = 0.0) -> None:
        """Publish this process's ``/diagnostics`` now (the timer does so every period); with ``wait_acked_s``,
        wait that long at most for every reader to acknowledge it (a last report before the process ends)."""
        array = DiagnosticArray(status=self._diagnostic_statuses())
        array.header.stamp = self.node.get_clock().now().to_msg()
        self.diagnostics_pub.publish(array)
        if wait_acked_s > 0:
            self.diagnostics_pub.wait_for_all_acked(Duration(nanoseconds=int(wait_acked_s * 1e9)))

    @abstractmethod
    def _diagnostic_statuses(self) -> list[DiagnosticStatus]:
        """The statuses of one ``/diagnostics`` message: each env's, and the command reader's drops."""

    @abstractmethod
    def _publish_current(self) -> None:
        """Publish every env's current record (the start of ``run``)."""

    @abstractmethod
    def _run_lockstep(self) -> None:
        """The lockstep loop, until ``_stopping`` is set."""

    @abstractmethod
    def _handle(self, raw: bytes) -> object:
        """One serialized command message from the reader."""

    @abstractmethod
    def _tick(self) -> None:
        """Free-running: step every env once with its held action and publish the records."""
