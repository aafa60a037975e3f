"""The policy node: answers every sim's step record with a joint command (thin shell over PolicyCore).

    python -m pher_learner_node.policy.node --ros-args -p sim_ids:="[fetch_reach_0]" \
        -p eval_sim_ids:="[fetch_reach_eval]" -p network.hidden_size:=64

Parameters: every LearnerConfig field (``network.*``, ``exploration.*``, ``ddpg.observation_clip`` are
used; the others are accepted so one params file serves learner and policy), plus

- ``sim_ids`` (string array): training sims served in TRAIN mode; empty: discover ``/pher/*/spec``.
- ``eval_sim_ids`` (string array): sims served in EVAL mode (also with discovery).
- ``run_id`` (string): with discovery, serve only the sims of this multi-host run (ids ``<run_id>_…``).
- ``seed`` (int): exploration and warm-up RNG.
- ``max_backlog_episodes`` (int, 0 = off): see :mod:`pher_learner_node.policy.core`.
- ``stats_period_s`` (float): period of ``/pher/policy/stats``.
- ``wait_for_learner`` (bool, default true): start a training episode only on a sim whose step stream a
  live learner subscribes to (a node that also writes ``LEARNER_STATS_TOPIC``, whatever its name). The node
  checks the ROS graph every ``LEARNER_CHECK_PERIOD_S`` and the learner's liveliness on its stats topic
  (``LEARNER_STATS_QOS``: a killed learner is known gone within ``LEARNER_LIVELINESS_S``, while its endpoints
  stay in the graph for 20 s).
  Until then each training sim waits at step 0 (its lockstep sim republishes it), so no episode is acted and
  lost before the learner listens or while it is respawned. ``false`` acts without a learner (e.g. driving
  sims only for a recorder). Eval sims wait for the learner's eval rounds anyway.

Standalone mode (no learner): ``-p policy_file:=policy.onnx`` (an export of ``pher-export``) or
``-p policy_file:=runs/x/checkpoint.pt`` serves every listed (``sim_ids`` and ``eval_sim_ids``) or
discovered sim in EVAL mode (deterministic, every episode) with that fixed policy; the weights topic
is not subscribed. A sim whose spec does not match the file (env id, contract version, sizes, action
bounds) is never sent a command: a listed sim ends the node with exit code 2 and one error line naming
the mismatch; a discovered one is logged and skipped. A missing or bad policy file: exit code 2.

    pher-policy-node --ros-args -p policy_file:=policy.onnx -p sim_ids:="[fetch_reach_0]"

Topics: subscribes ``/pher/<sim>/spec`` and ``/pher/<sim>/step`` per sim and the latched
``/pher/policy/weights``; publishes ``/pher/<sim>/joint_command`` and ``/pher/policy/stats``. A sim whose spec
names a batch (a sim process stepping several envs, :mod:`pher_msgs_py.batch`) is served through its batch:
``/pher/<batch>/step_batch`` in, one ``/pher/<batch>/command_batch`` per answered batch out.

Spinning: one executor callback is taken (blocking); when several sims are served, the step records
other sims have already delivered are taken too (one non-blocking take per subscription, no wait),
and then all pending records are answered in one batch per mode. Latency = time from entering the step callback to handing the command to ``publish``.
"""

from __future__ import annotations

import functools
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

import rclpy
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import ok, try_shutdown
from std_msgs.msg import Float64MultiArray, String, UInt8MultiArray

from pher_learner_node.config import DDPGConfig, LearnerConfig, MatmulPrecision
from pher_learner_node.node_support import (
    NODE_CONFIG_ERRORS,
    declare_learner_config,
    make_executor,
    run_id_parameter,
    stop_on_signals,
)
from pher_learner_node.policy.blas_threads import limit_blas_threads
from pher_learner_node.policy.core import PolicyCore, PolicyMode, RejectReason
from pher_learner_node.policy.file import LoadedPolicy, PolicyFileError, load_policy_file
from pher_learner_node.sim_discovery import SimDiscovery
from pher_learner_node.stack.roles import run_prefix
from pher_msgs_py import ContractError, EnvSpec
from pher_msgs_py.exit_codes import ExitCode
from pher_msgs_py.node_lifecycle import run_node
from pher_msgs_py.parameters import int_parameter, positive_float_parameter, sim_id_list
from pher_msgs_py.qos_profiles import COMMAND_QOS, LATCHED_QOS, LEARNER_STATS_QOS, STATS_QOS, STEP_QOS
from pher_msgs_py.ros_env import ensure_ros_isolation
from pher_msgs_py.ros_messages import to_msg
from pher_msgs_py.stack_key import load_stack_key
from pher_msgs_py.topics import (
    LEARNER_STATS_TOPIC,
    POLICY_STATS_TOPIC,
    POLICY_WEIGHTS_TOPIC,
    command_batch_topic,
    command_topic,
    step_batch_topic,
    step_topic,
)

LEARNER_CHECK_PERIOD_S = 0.25
"""How often ``wait_for_learner`` looks for the learner's step subscriptions in the ROS graph."""
ACTING_DEFAULTS = LearnerConfig(ddpg=DDPGConfig(matmul_precision=MatmulPrecision.FP32))
"""The policy node's parameter defaults: LearnerConfig's, except ``ddpg.matmul_precision``, the update's
arithmetic, which a node that does not train never uses: resolving the CPU's fastest one would import
torch, and this node acts, validates and loads weights with numpy alone. The learner resolves its own."""


class PolicyNode(Node):
    def __init__(self) -> None:
        # no parameter services: fewer entities in the executor's wait set on the per-step path
        super().__init__("pher_policy", start_parameter_services=False)
        self.log: Any = self.get_logger()  # type: ignore[no-untyped-call]
        self.config = declare_learner_config(self, ACTING_DEFAULTS)
        self.sim_ids = sim_id_list(self, "sim_ids")
        self.eval_sim_ids = sim_id_list(self, "eval_sim_ids")
        run_id = run_id_parameter(self)
        self.sim_prefix = run_prefix(run_id)
        seed = int_parameter(self, "seed", 0, minimum=0)
        backlog = int_parameter(self, "max_backlog_episodes", 0, minimum=0)
        stats_period = positive_float_parameter(self, "stats_period_s", 1.0)
        policy_file = str(self.declare_parameter("policy_file", "").value)
        wait_for_learner = bool(self.declare_parameter("wait_for_learner", True).value)  # rclpy checks the type
        self.core = PolicyCore(self.config, seed, backlog, load_stack_key(), run_id)
        self.standalone: LoadedPolicy | None = None
        self.fatal_error: str | None = None
        """A config error found while running (a listed sim that does not match the policy file)."""
        if policy_file:
            self.standalone = load_policy_file(policy_file)
            self.core.serve_fixed(self.standalone.actor)
        self.command_publishers: dict[str, Publisher] = {}
        self._step_subscriptions: dict[str, Any] = {}
        """Per-sim step subscriptions, and one per batch (keyed by the batch id)."""
        self.batch_of: dict[str, str] = {}
        """Batched sims → their batch id."""
        self.batch_publishers: dict[str, Publisher] = {}
        self._last_weights: UInt8MultiArray | None = None
        self.stats_publisher = self.create_publisher(Float64MultiArray, POLICY_STATS_TOPIC, STATS_QOS)
        if self.standalone is None:
            self.create_subscription(UInt8MultiArray, POLICY_WEIGHTS_TOPIC, self._on_weights, LATCHED_QOS)
        self._waiting_logged: set[str] = set()
        self._learner_alive = False
        if wait_for_learner and self.standalone is None:
            self.core.learner_listening = set()
            self.create_timer(LEARNER_CHECK_PERIOD_S, self._check_learner)
            self.create_subscription(
                Float64MultiArray, LEARNER_STATS_TOPIC, lambda _raw: None, LEARNER_STATS_QOS, raw=True,
                event_callbacks=SubscriptionEventCallbacks(liveliness=self._on_learner_liveliness),
            )  # fmt: skip
        self.create_timer(stats_period, self._publish_stats)
        self.sims = SimDiscovery(self, self._on_spec, self.sim_prefix)
        self.batches = self.sims.batches
        self.discover = not self.sim_ids
        self.sims.watch_all([*self.sim_ids, *self.eval_sim_ids])
        if self.discover:
            self.sims.start_discovering()
            self.sims.discover()
        if self.standalone is not None:
            info = self.standalone.info
            self.log.info(
                f"standalone: {self.standalone.kind} policy {policy_file} ({info.env_id}, sha256 "
                f"{self.standalone.sha256[:12]}) serving {[*self.sim_ids, *self.eval_sim_ids] or 'discovered sims'} (eval)"
            )
        else:
            self.log.info(f"serving {self.sim_ids or 'discovered sims'} (train) and {self.eval_sim_ids} (eval)")

    # -- sims ------------------------------------------------------------------------------------
    def _on_spec(self, sim_id: str, message: String) -> None:
        if sim_id in self._step_subscriptions or sim_id in self.batch_of:
            return  # a respawned sim re-announces the same spec
        try:
            spec = EnvSpec.from_msg(message)
            standalone = self.standalone is not None
            mode = PolicyMode.EVAL if standalone or sim_id in self.eval_sim_ids else PolicyMode.TRAIN
            if self.standalone is not None:  # refused before any command is sent
                self.standalone.info.check_spec(spec)
            self.core.add_sim(spec, mode)
        except (ContractError, ValueError) as error:
            self.log.error(f"not serving {sim_id}: {error}")
            if self.standalone is not None and sim_id in (*self.sim_ids, *self.eval_sim_ids):
                self.fatal_error = f"sim {sim_id} does not match the policy file {self.standalone.path}: {error}"
            return
        if spec.batch:
            self._join_batch(spec)
        else:
            self.command_publishers[sim_id] = self.create_publisher(
                Float64MultiArray, command_topic(sim_id), COMMAND_QOS
            )
            self._step_subscriptions[sim_id] = self.create_subscription(  # raw: decoded from the CDR bytes (step_codec)
                Float64MultiArray, step_topic(sim_id), functools.partial(self._on_step, sim_id), STEP_QOS, raw=True
            )
        via = f" through batch {spec.batch}" if spec.batch else ""
        self.log.info(f"serving {sim_id} ({spec.env_id}) in {mode.value} mode{via}")
        if self.core.train_actor is None and self._last_weights is not None:
            self._on_weights(self._last_weights)

    def _join_batch(self, spec: EnvSpec) -> None:
        self.sims.join_batch(spec, self._serve_batch)
        self.batch_of[spec.sim_id] = spec.batch

    def _serve_batch(self, batch_id: str) -> None:
        self.batch_publishers[batch_id] = self.create_publisher(
            Float64MultiArray, command_batch_topic(batch_id), COMMAND_QOS
        )
        self._step_subscriptions[batch_id] = self.create_subscription(
            Float64MultiArray, step_batch_topic(batch_id), functools.partial(self._on_step_batch, batch_id),
            STEP_QOS, raw=True,
        )  # fmt: skip

    def _on_learner_liveliness(self, info: Any) -> None:
        """The learner's stats writer is alive (its lease, ``LEARNER_LIVELINESS_S``) or not."""
        self._learner_alive = info.alive_count > 0
        self._check_learner()

    def _learner_nodes(self) -> set[tuple[str, str]]:
        """(namespace, name) of the nodes that write the learner's stats topic: learners by role, whatever a
        remap named them (a recorder or an echo also subscribes to the steps, but writes no learner stats)."""
        return {
            (info.node_namespace, info.node_name) for info in self.get_publishers_info_by_topic(LEARNER_STATS_TOPIC)
        }

    def _check_learner(self) -> None:
        """``wait_for_learner``: the training sims a live learner listens to (a graph query per step stream)."""
        listening: set[str] = set()
        heard: dict[str, bool] = {}
        learners: set[tuple[str, str]] | None = None
        for sim_id, mode in self.core.modes.items():
            if mode is not PolicyMode.TRAIN:
                continue
            batch_id = self.batch_of.get(sim_id)
            topic = step_batch_topic(batch_id) if batch_id is not None else step_topic(sim_id)
            if self._learner_alive and topic not in heard:
                if learners is None:
                    learners = self._learner_nodes()
                readers = self.get_subscriptions_info_by_topic(topic)
                heard[topic] = any((reader.node_namespace, reader.node_name) in learners for reader in readers)
            if heard.get(topic, False):
                listening.add(sim_id)
            elif sim_id not in self._waiting_logged:
                self._waiting_logged.add(sim_id)
                self.log.info(f"{sim_id}: no learner listens to {topic}: its training episodes wait for one "
                              "(wait_for_learner; -p wait_for_learner:=false acts without one)")  # fmt: skip
        before = self.core.learner_listening or set()
        for sim_id in sorted(before - listening):
            self.log.warning(f"{sim_id}: no learner listens to its steps any more: new training episodes wait")
        for sim_id in sorted(listening - before):
            self.log.info(f"{sim_id}: a learner listens to its steps: training episodes start")
        self.core.learner_listening = listening
        if listening - before:
            self.core.release_held()

    # -- hot path ----------------------------------------------------------------------------------
    def _on_step(self, sim_id: str, message: bytes) -> None:
        self.core.on_step(sim_id, message, time.perf_counter())

    def _on_step_batch(self, batch_id: str, message: bytes) -> None:
        received_s = time.perf_counter()
        try:
            records = self.batches[batch_id].records(message)
        except ContractError as error:
            self.core.counters.rejected[RejectReason.MALFORMED_STEP] += 1
            self.log.warning(f"rejected a step batch of {batch_id}: {error}", throttle_duration_sec=5.0)
            return
        for sim_id, decoded in records:
            self.core.on_decoded(sim_id, decoded, received_s)

    def answer_pending(self) -> None:
        """Publish every pending record's command: per sim, or one message per batch."""
        batched: dict[str, list[tuple[str, int, int, Any]]] = {}
        received: list[float] = []
        for view, action in self.core.act_pending_actions():
            batch_id = self.batch_of.get(view.sim_id)
            if batch_id is None:
                codec = self.core.codecs[view.sim_id]
                self.command_publishers[view.sim_id].publish(codec.command_bytes(view.episode, view.step, action))
                self.core.record_latency(view.received_s, time.perf_counter())
            else:
                batched.setdefault(batch_id, []).append((view.sim_id, view.episode, view.step, action))
                received.append(view.received_s)
        for batch_id, commands in batched.items():
            self.batch_publishers[batch_id].publish(self.batches[batch_id].command_bytes(commands))
        sent_s = time.perf_counter()
        for received_s in received:
            self.core.record_latency(received_s, sent_s)

    def _on_weights(self, message: UInt8MultiArray) -> None:
        self._last_weights = message
        if self.core.manifest is None:
            return
        round_before, done_before = self.core.eval_round, self.core.training_done
        stale_before = self.core.counters.rejected[RejectReason.STALE_WEIGHTS]
        loaded = self.core.on_weights(message, time.perf_counter())
        if self.core.eval_round != round_before:
            self.log.info(f"evaluation round {self.core.eval_round}: {self.core.eval_remaining} episode(s)")
        if self.core.training_done and not done_before:
            self.log.info("the learner is done training: no new training episodes")
        if not loaded and stale_before == 0 and self.core.counters.rejected[RejectReason.STALE_WEIGHTS] == 1:
            self.log.warning(  # once: later ones are only counted (weights_rejected, stale_weights)
                f"refused a validly signed weights payload that is not newer than the loaded version "
                f"{self.core.counters.weights_version} (replayed or late); every such payload is counted in "
                "weights_rejected, and this is logged once"
            )
        elif not loaded:
            self.log.warning(
                f"rejected a weights payload (rejected so far: {self.core.counters.weights_rejected}); "
                f"keeping weights version {self.core.counters.weights_version}",
                throttle_duration_sec=5.0,
            )

    def _publish_stats(self) -> None:
        self.stats_publisher.publish(to_msg(self.core.stats()))

    def _take_waiting_steps(self) -> None:
        """Take the step records other sims have already delivered (one non-blocking take each).

        Cheaper than another executor wait (which rebuilds the wait set); the executor later finds
        nothing to take for these and skips them.
        """
        for key, subscription in self._step_subscriptions.items():
            if key in self.core.pending:
                continue
            callback = self._on_step_batch if key in self.batches else self._on_step
            try:
                with subscription.handle:
                    taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
            except Exception:  # InvalidHandle during shutdown
                return
            if taken is not None:
                callback(key, taken[0])

    def spin(self, executor: Executor, stop: threading.Event) -> None:
        """Take one callback; if it left a record pending, batch it with any other waiting ones."""
        while ok(context=self.context) and not stop.is_set() and self.fatal_error is None:
            executor.spin_once(timeout_sec=0.2)
            if not self.core.pending:
                continue
            if len(self._step_subscriptions) > 1:
                self._take_waiting_steps()
            self.answer_pending()


def main(argv: Sequence[str] | None = None) -> int:
    ensure_ros_isolation()
    limit_blas_threads(1)  # the actor's few-row products: OpenBLAS's threads only cost (blas_threads.py)
    stop = stop_on_signals()
    rclpy.init(args=list(argv) if argv is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)

    def run(node: PolicyNode) -> int:
        executor = make_executor()
        executor.add_node(node)
        node.spin(executor, stop)
        if node.fatal_error is not None:
            print(f"pher_policy_node: error: {node.fatal_error}", file=sys.stderr)
            return ExitCode.CONFIG_ERROR
        return ExitCode.OK

    # nothing to save at the end: only the ROS teardown is left
    return run_node(
        "pher_policy_node", PolicyNode, run, config_errors=(PolicyFileError, *NODE_CONFIG_ERRORS),
        destroy=PolicyNode.destroy_node, shutdown=try_shutdown,
    )  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
