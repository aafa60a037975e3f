"""run_stack's own small ROS node: reads the learner's and policy's stats, drives the bar, decides when to stop.

The loop: spin the stats subscriptions, let the supervisor respawn crashed children, and stop when
the learner reports ``epoch >= train.epochs`` (finished), on SIGINT/SIGTERM (interrupted), or when a
child that may not be respawned exits (failed). Stopping = :meth:`Supervisor.stop` (SIGINT to every
child, the learner writes its checkpoint, process groups are killed).

It also reads /diagnostics: every node's "dropped messages" status (:mod:`pher_msgs_py.drops`), the last
one of each process, summed per node over its respawns, is the outcome's ``dropped_messages``
(node → topic → messages never received; the recorder's include what it missed while it was down). And each
sim's status carries its ``env_failures`` (docs/sim_node.md, *Env failures*): every new one is printed with the
status message that names it, and the outcome's ``env_failures`` is sim → failures, over its respawns.
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from collections.abc import Iterator, Mapping
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from pher_learner_node.stack.progress import Progress
from pher_learner_node.stack.settings import StackSettings
from pher_learner_node.stack.supervisor import EventKind, Supervisor
from pher_msgs_py import ContractError, LearnerStats, PolicyStats
from pher_msgs_py.drops import drops_from_status
from pher_msgs_py.exit_codes import ExitCode
from pher_msgs_py.qos_profiles import STATS_QOS
from pher_msgs_py.ros_env import DISCOVERY_VARIABLE, Discovery
from pher_msgs_py.stats import host_counts_from_msg
from pher_msgs_py.tools.graph import tool_node
from pher_msgs_py.topics import DIAGNOSTICS_TOPIC, LEARNER_HOSTS_TOPIC, LEARNER_STATS_TOPIC, POLICY_STATS_TOPIC
from pher_sim_node.outcomes import ENV_FAILURES_KEY


def sum_drops(latest: dict[tuple[str, str], dict[str, int]]) -> dict[str, dict[str, int]]:
    """``{(node, process): {topic: n}}`` (each process's last report) → ``{node: {topic: n summed over processes}}``."""
    total: dict[str, dict[str, int]] = {}
    for (node, _process), counts in sorted(latest.items()):
        node_total = total.setdefault(node, {})
        for topic, n in counts.items():
            node_total[topic] = node_total.get(topic, 0) + n
    return total


def env_failures_from_status(status: DiagnosticStatus) -> int | None:
    """A sim's ``env_failures`` count from its ``/diagnostics`` status; None for any other status."""
    value = next((kv.value for kv in status.values if kv.key == ENV_FAILURES_KEY), None)
    return int(value) if value is not None and value.isdigit() else None


class EnvFailureTally:
    """Each sim's env failures over all its processes, from its ``/diagnostics`` reports.

    A sim's counter is monotone within a process and restarts at 0 in a respawned one, so a report below the
    last one banks the last one: total = banked + latest. A sim process that ends on an error (an env that cannot
    reset) reports once more before it exits; only one killed outright (SIGKILL, a segfault) takes the failures
    of its last diagnostics period with it.
    """

    def __init__(self) -> None:
        self._banked: dict[str, int] = {}
        self._latest: dict[str, int] = {}

    def observe(self, sim_id: str, count: int) -> int:
        """Record a report of ``count``; returns the failures new since the sim's last report."""
        latest = self._latest.get(sim_id, 0)
        if count < latest:  # a new process
            self._banked[sim_id] = self._banked.get(sim_id, 0) + latest
            latest = 0
        self._latest[sim_id] = count
        return count - latest

    def totals(self) -> dict[str, int]:
        """sim id → failures, for the sims that had any."""
        sims = sorted(set(self._banked) | set(self._latest))
        totals = {sim: self._banked.get(sim, 0) + self._latest.get(sim, 0) for sim in sims}
        return {sim: n for sim, n in totals.items() if n}


@contextlib.contextmanager
def supervisor_client(
    name: str, discovery: Discovery | Mapping[str, str]
) -> Iterator[tuple[Node, SingleThreadedExecutor, list[int]]]:
    """The supervising process's own rclpy node in a private context, for run_stack and evaluate.py.

    Sets the discovery variables (a range, or every variable of the run) before rclpy starts, then runs the
    tools' node manager (:func:`pher_msgs_py.tools.graph.tool_node`): SIGINT and SIGTERM are appended to the
    yielded list instead of raising (the caller stops its children cleanly and then returns); on exit the
    executor, node and context are shut down and the signal handlers restored.
    """
    if isinstance(discovery, Discovery):
        os.environ[DISCOVERY_VARIABLE] = discovery.value
    else:
        os.environ.update(discovery)
    with tool_node(name, parameter_services=True) as (node, executor, stop):
        yield node, executor, stop.signals


def run_monitor(
    supervisor: Supervisor,
    settings: StackSettings,
    discovery: Discovery | Mapping[str, str],
    show_progress: bool = True,
) -> dict[str, Any]:
    """``discovery``: the range, or every discovery variable of the run (ros_env.discovery_environment)."""
    with supervisor_client("pher_run_stack", discovery) as (node, executor, received):
        return _monitor(supervisor, settings, show_progress, node, executor, received)


def _monitor(
    supervisor: Supervisor,
    settings: StackSettings,
    show_progress: bool,
    node: Node,
    executor: SingleThreadedExecutor,
    received: list[int],
) -> dict[str, Any]:
    config = settings.learner_config
    progress = Progress(config.train.epochs, f"{config.train.env_id} {config.replay.mode.value}", show_progress)

    def on_learner(message: Float64MultiArray) -> None:
        try:
            progress.update(LearnerStats.from_msg(message))
        except ContractError as error:
            progress.write(f"run_stack: bad learner stats: {error}")

    def on_policy(message: Float64MultiArray) -> None:
        with contextlib.suppress(ContractError):
            progress.policy = PolicyStats.from_msg(message)

    drops: dict[tuple[str, str], dict[str, int]] = {}
    env_failures = EnvFailureTally()

    def on_diagnostics(message: DiagnosticArray) -> None:
        for status in message.status:
            parsed = drops_from_status(status)
            if parsed is not None:
                drops[(parsed[0], status.hardware_id)] = parsed[1]
                continue
            failures = env_failures_from_status(status)
            if failures is not None and env_failures.observe(status.hardware_id, failures):
                progress.env_failures = sum(env_failures.totals().values())
                progress.write(
                    f"run_stack: env failure in {status.hardware_id}, its episode abandoned: {status.message}"
                )

    node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, on_diagnostics, 100)
    node.create_subscription(Float64MultiArray, LEARNER_STATS_TOPIC, on_learner, STATS_QOS)
    node.create_subscription(Float64MultiArray, POLICY_STATS_TOPIC, on_policy, STATS_QOS)
    episodes_per_host: dict[str, int] = {}

    def on_hosts(message: Float64MultiArray) -> None:
        with contextlib.suppress(ContractError):
            episodes_per_host.update(host_counts_from_msg(message))

    node.create_subscription(Float64MultiArray, LEARNER_HOSTS_TOPIC, on_hosts, STATS_QOS)
    start = time.monotonic()
    reason = "finished"
    failed: dict[str, Any] = {}
    try:
        supervisor.start()
        while True:
            executor.spin_once(timeout_sec=0.1)
            if received:
                reason = "interrupted"
                break
            for event in supervisor.poll():
                if event.kind is EventKind.RESPAWNED:
                    progress.respawns = supervisor.respawns
                    progress.write(
                        f"run_stack: {event.name} exited with {event.exit_code}; respawned ({event.respawns}/"
                        f"{supervisor.max_respawns}), log in logs/{event.name}.log"
                    )
                else:
                    failed = {"child": event.name, "exit_code": event.exit_code, "respawns": event.respawns,
                              "error": event.error_line}  # fmt: skip
            if failed:
                reason = "failed"
                why = ("a config error, never respawned" if failed["exit_code"] == ExitCode.CONFIG_ERROR
                       else f"may not be respawned (respawns {failed['respawns']}/{supervisor.max_respawns})")  # fmt: skip
                progress.write(
                    f"run_stack: {failed['child']} exited with {failed['exit_code']} ({why}); stopping. "
                    f"Its last error: {failed['error'] or '(empty log)'} (logs/{failed['child']}.log)"
                )
                break
            if progress.last is not None and progress.last.epoch >= config.train.epochs:
                break
    finally:
        progress.write("run_stack: stopping the nodes (the learner writes its checkpoint)...")
        codes = supervisor.stop()
        with contextlib.suppress(Exception):  # the children's last reports, sent while stopping
            end = time.monotonic() + 0.3
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
        progress.close()
    last = progress.last
    outcome: dict[str, Any] = {
        "reason": reason,
        "wall_s": time.monotonic() - start,
        "stop_exit_codes": codes,
        "epoch": last.epoch if last else 0,
        "env_steps": last.env_steps if last else 0,
        "updates": last.updates if last else 0,
        "test_success": last.test_success if last else math.nan,
        "dropped_episodes": last.dropped_episodes if last else 0,
        "policy_latency_mean_ms": progress.policy.latency_mean_ms if progress.policy else math.nan,
        "policy_latency_p99_ms": progress.policy.latency_p99_ms if progress.policy else math.nan,
        "policy_weights_rejected": progress.policy.weights_rejected if progress.policy else 0,
        "episodes_per_host": dict(sorted(episodes_per_host.items())),
        "dropped_messages": sum_drops(drops),
        "env_failures": env_failures.totals(),
    }
    if failed:
        outcome["failed"] = failed
    return outcome
