"""A sim process stepping several envs, with one step batch and one command batch per round (docs/sim_node.md).

    python -m pher_sim_node --ros-args -p env_id:=FetchPush-v4 -p sim_id:=fetch_push_b0 \\
        -p batch_sim_ids:="[fetch_push_0, fetch_push_1, fetch_push_2, fetch_push_3]" -p seed:=0

``sim_id`` names the batch (``/pher/<batch>/step_batch``, ``/pher/<batch>/command_batch``,
:mod:`pher_msgs_py.batch`); env ``j`` of ``batch_sim_ids`` is the sim ``batch_sim_ids[j]`` with seed
``seed + j`` (so a batch of ``fetch_push_0..3`` seeded ``s`` steps the envs that four single sims seeded
``s .. s+3`` would), and every other parameter is the single sim node's, applied to each env. Each env keeps
its own latched spec (naming the batch), goal, joint_states, clock, camera and reset service, so tools see N
ordinary sims; only the step stream and the commands are shared.

Lockstep per env, as in :class:`~pher_sim_node.node.SimNode`: a command batch is split and each command goes
to its env's :class:`~pher_sim_node.core.SimCore` (stale, early and invalid ones are dropped and counted
there); the records of every env that moved go out in one batch. Each env has its own step timeout: an env
without a valid command for ``step_timeout_s`` republishes (or truncates) on its own, in a batch of the envs
that timed out together. A batch that is malformed as a whole (layout, a sim it does not serve, NaN) is
rejected whole and counted in the batch's diagnostics. Threads as in the single sim node.
"""

from __future__ import annotations

import functools
import os
import time
from dataclasses import replace
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from pher_msgs_py import ContractError, StepRecord, qos_profiles, topics
from pher_msgs_py.batch_codec import RawCommandBatchCodec, RawStepBatchCodec
from pher_sim_node.config import SimConfig
from pher_sim_node.core import SimCore
from pher_sim_node.direct import DirectReader
from pher_sim_node.env_topics import EnvTopics
from pher_sim_node.outcomes import PROGRESS, Reject, reject_of
from pher_sim_node.requests import RequestQueue
from pher_sim_node.shell import IDLE_WAIT_S, NO_JOINT_STATES, NODE_NAME, SimShell


def batch_configs(config: SimConfig, sim_ids: list[str]) -> list[SimConfig]:
    """Each env's SimConfig: ``config`` (whose ``sim_id`` is the batch id) with its own id and seed ``seed + j``."""
    batch_id = config.sim_id
    if len(set(sim_ids)) != len(sim_ids):
        raise ValueError(f"parameter batch_sim_ids repeats a sim id: {sim_ids}")
    if batch_id in sim_ids:
        raise ValueError(f"parameter sim_id {batch_id!r} names the batch and must differ from batch_sim_ids")
    if config.seed + len(sim_ids) > 2**32:
        raise ValueError(f"parameter seed {config.seed} + {len(sim_ids)} envs leaves [0, 2**32)")
    return [replace(config, sim_id=sim_id, seed=config.seed + j, batch=batch_id) for j, sim_id in enumerate(sim_ids)]


class SimBatchNode(SimShell):
    """N envs behind one step batch and one command batch; ``run()`` blocks until ``stop()``."""

    def __init__(self, node: Node, config: SimConfig, extra: dict[str, Any]) -> None:
        super().__init__(node, config)
        self.extra = extra
        self.batch_id = config.sim_id
        self.cores: list[SimCore] = []
        try:
            for env_config in batch_configs(config, list(extra["batch_sim_ids"])):
                self.cores.append(SimCore(env_config))
        except BaseException:
            for core in self.cores:
                core.close()
            raise
        render = config.render_size is not None
        self.topics = [
            EnvTopics(node, core, extra["tools_rate_hz"], extra["camera_rate_hz"], render) for core in self.cores
        ]
        self.step_pub = node.create_publisher(
            Float64MultiArray, topics.step_batch_topic(self.batch_id), qos_profiles.STEP_QOS,
            event_callbacks=PublisherEventCallbacks(matched=self._on_step_matched),
        )  # fmt: skip
        self.diagnostics_pub = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS_TOPIC, 10)
        self.reader: DirectReader[Float64MultiArray] = DirectReader(
            node, Float64MultiArray, topics.command_batch_topic(self.batch_id), qos_profiles.COMMAND_QOS, raw=True
        )
        self._steps = RawStepBatchCodec([(core.spec.sim_id, core.spec.sizes) for core in self.cores])
        self._commands = RawCommandBatchCodec([(core.spec.sim_id, core.spec.action_size) for core in self.cores])
        self.rejected_batches: dict[Reject, int] = dict.fromkeys(Reject, 0)
        """Command batches rejected whole (their layout or a value), by kind."""
        for j, core in enumerate(self.cores):
            node.create_service(Trigger, topics.reset_service(core.spec.sim_id), functools.partial(self._on_reset, j))
        node.add_on_set_parameters_callback(self._on_set_parameters)
        node.create_timer(extra["diagnostics_period_s"], self.publish_diagnostics)
        self.requests = RequestQueue(self.reader.wake)
        node.get_logger().info(
            f"{config.env_ref} x{len(self.cores)} as /pher/{self.batch_id} ({', '.join(self.sim_ids)}; "
            f"{config.mode.value}, seeds {config.seed}..{config.seed + len(self.cores) - 1}, "
            f"{config.timeout_summary}){NO_JOINT_STATES if not self.cores[0].spec.joint_states else ''}"
        )

    @property
    def sim_ids(self) -> list[str]:
        return [core.spec.sim_id for core in self.cores]

    # ---- executor-thread callbacks ------------------------------------------------------------------
    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Only ``seed`` may change at run time: env ``j``'s next reset is seeded ``seed + j``."""
        for parameter in parameters:
            if parameter.name != "seed":
                return SetParametersResult(successful=False, reason=f"{parameter.name} is read-only at run time")
            value = parameter.value
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 2**32 - len(self.cores):
                return SetParametersResult(
                    successful=False, reason=f"seed must be an int in [0, 2**32 - {len(self.cores)}], got {value!r}"
                )
        for parameter in parameters:
            self.requests.submit(functools.partial(self._set_seed, int(parameter.value)))
        return SetParametersResult(successful=True)

    def _set_seed(self, seed: int) -> str:
        for j, core in enumerate(self.cores):
            core.set_seed(seed + j)
        return f"next resets seeded with {seed}..{seed + len(self.cores) - 1}"

    def _on_reset(self, index: int, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        request = self.requests.submit(functools.partial(self._reset, index), wait_s=10.0)
        return request.answer(response)

    def _reset(self, index: int) -> str:
        record = self.cores[index].reset()
        self._publish([(index, record)])
        return f"episode {record.episode}"

    def _on_step_matched(self, info: Any) -> None:
        """A new step subscriber: re-send every env's current record so that it need not wait for a timeout."""
        if info.current_count_change > 0:
            self.requests.submit(self._republish_current)

    def _republish_current(self) -> str:
        self.step_pub.publish(self._steps.encode([(j, core.current) for j, core in enumerate(self.cores)]))
        return "republished"

    def _diagnostic_statuses(self) -> list[DiagnosticStatus]:
        statuses = [env_topics.status(NODE_NAME, f" (batch {self.batch_id})") for env_topics in self.topics]
        batch_status = DiagnosticStatus(
            level=DiagnosticStatus.OK, name=f"{NODE_NAME}: batch {self.batch_id}", hardware_id=self.batch_id,
            message=f"{len(self.cores)} envs",
            values=[KeyValue(key=f"rejected_batches_{kind.value}", value=str(n)) for kind, n in self.rejected_batches.items()],
        )  # fmt: skip
        drops = self.reader.drops.status(f"sim_{self.batch_id}", str(os.getpid()))
        return [*statuses, batch_status, drops]

    # ---- lockstep thread (SimShell) -----------------------------------------------------------------
    def _publish_current(self) -> None:
        self._publish([(j, core.current) for j, core in enumerate(self.cores)])

    def _run_lockstep(self) -> None:
        timeout_s = self.config.step_timeout_s
        count = len(self.cores)
        deadlines = [time.monotonic() + timeout_s] * count if timeout_s > 0 else None
        reader = self.reader
        while not self._stopping.is_set():
            now = time.monotonic()
            wait_s = IDLE_WAIT_S if deadlines is None else min(IDLE_WAIT_S, max(0.0, min(deadlines) - now))
            for env_topics in self.topics:
                if env_topics.tools_pending:
                    wait_s = min(wait_s, max(0.0, env_topics.tools_due - now))
            ready = reader.wait(wait_s)
            served = self.requests.serve()
            if not ready:
                now = time.monotonic()
                for env_topics in self.topics:
                    env_topics.publish_pending_tools(now)  # idle: the latest state, skipped by the rate limit
            progressed: set[int] = set(range(count)) if served else set()
            while (message := reader.take()) is not None:
                progressed |= self._handle(message)
            if deadlines is None:
                continue
            now = time.monotonic()
            for j in progressed:
                deadlines[j] = now + timeout_s
            expired = [j for j in range(count) if now >= deadlines[j]]
            if expired:
                entries = [(j, record) for j in expired for record in self.cores[j].on_timeout().records]
                for j in expired:
                    deadlines[j] = now + timeout_s
                self._publish(entries)

    def _tick(self) -> None:
        entries: list[tuple[int, StepRecord]] = []
        for j, core in enumerate(self.cores):
            outcome = core.tick()
            self.log_outcome(core.spec.sim_id, outcome)
            entries.extend((j, record) for record in outcome.records)
        self._publish(entries)

    def _handle(self, raw: bytes) -> set[int]:
        """A serialized command batch: each command to its env; returns the envs that stepped."""
        try:
            commands = self._commands.commands(raw)
        except ContractError as error:
            self.rejected_batches[reject_of(error)] += 1
            self.node.get_logger().warning(f"rejected command batch: {error}", throttle_duration_sec=1.0)
            return set()
        except Exception as error:  # defensive: no input may crash the node
            self.node.get_logger().error(f"command batch handling failed: {type(error).__name__}: {error}")
            return set()
        entries: list[tuple[int, StepRecord]] = []
        applied: set[int] = set()
        for index, episode, step, action in commands:
            outcome = self.cores[index].handle_decoded(episode, step, action)
            if outcome.kind in PROGRESS:
                applied.add(index)
            self.log_outcome(self.cores[index].spec.sim_id, outcome)
            entries.extend((index, record) for record in outcome.records)
        if entries:
            self._publish(entries)
        return applied

    def _publish(self, entries: list[tuple[int, StepRecord]]) -> None:
        """One step batch (the hot path), then each env's derived topics."""
        if not entries:
            return
        self.step_pub.publish(self._steps.encode(entries))
        for j, env_topics in enumerate(self.topics):
            records = tuple(record for index, record in entries if index == j)
            if records:
                env_topics.after_records(records)

    def destroy(self) -> None:
        for core in self.cores:
            core.close()
        self.node.destroy_node()
