"""The learner node: assembles every sim's episodes and trains PHER on them (thin shell over LearnerLoop).

    python -m pher_learner_node.learner.node --ros-args -p train.env_id:=FetchReach-v4 \
        -p sim_ids:="[fetch_reach_0]" -p eval_sim_ids:="[fetch_reach_eval]" -p out_dir:=runs/x -p train.epochs:=5

Parameters: every LearnerConfig field as ``<section>.<field>`` (``replay.mode``, ``ddpg.batch_size``,
``train.epochs``…, see ``pher_learner_node/config.py``), plus the node's own:

- ``sim_ids``, ``eval_sim_ids`` (string arrays): training and evaluation sims; ``sim_ids`` empty:
  discover ``/pher/*/spec`` (every sim not in ``eval_sim_ids`` is a training sim).
- ``run_id`` (string): a multi-host run's id (pher_learner_node/stack/roles.py): discovery takes only sims
  named ``<run_id>_…``, and training episodes are counted per sim host on ``/pher/learner/hosts``.
- ``host_label`` (string): the host that sims without a host in their id count for (default ``local``).
- ``out_dir`` (string): run folder for ``checkpoint.pt`` and ``progress.csv``; empty: no files.
- ``resume`` (bool): load ``out_dir/checkpoint.pt`` (networks, optimizers, normalizers, replay buffer
  with priorities, RNGs, counters, CSV rows) and continue; ``train.epochs`` may raise the total.
- ``weights_interval``, ``checkpoint_period_s``, ``eval_round_timeout_s``: see :class:`LoopSettings`.
- ``stats_period_s`` (float): period of ``/pher/learner/stats``.

A sim whose spec names a batch (a sim process stepping several envs, :mod:`pher_msgs_py.batch`) is heard on
``/pher/<batch>/step_batch`` (one subscription per batch), each batch split into its sims' records, which then
take the per-sim path unchanged.

A sim whose spec names another env than ``train.env_id`` (which the checkpoint and exported policies record),
or sizes other than the local env's, or another env or sizes than the first sim's, is ignored with an error
in the log. The reward function comes from the env itself:
``gymnasium.make(spec.env_id).unwrapped.compute_reward``. Training runs in its own thread (see learner_loop).
SIGINT/SIGTERM: the training thread stops after its current update, writes the checkpoint, exit 0.
"""

from __future__ import annotations

import functools
import os
import sys
import threading
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import rclpy
import torch
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import ok, try_shutdown
from std_msgs.msg import Float64MultiArray, String, UInt8MultiArray

from pher_learner_node.checkpoint import CheckpointError, load_checkpoint
from pher_learner_node.config import ConfigError
from pher_learner_node.front_door import FrontDoorError, check_env_id
from pher_learner_node.learner.core import LearnerCore
from pher_learner_node.learner.episode_assembly import EpisodeAssembler
from pher_learner_node.learner.loop import LearnerLoop, LoopSettings
from pher_learner_node.node_support import (
    NODE_CONFIG_ERRORS,
    declare_learner_config,
    host_label_parameter,
    make_executor,
    run_id_parameter,
    stop_on_signals,
)
from pher_learner_node.params import unflatten, unflatten_recorded
from pher_learner_node.run_folder import CHECKPOINT_NAME
from pher_learner_node.sim_discovery import SimDiscovery
from pher_learner_node.stack.roles import run_prefix, sim_host
from pher_learner_node.step_codec import StepCodec
from pher_learner_node.training.rollout import task_info
from pher_msgs_py import ContractError, EnvSpec, StepRecord, WeightsPayload
from pher_msgs_py.drops import DropCounters
from pher_msgs_py.exit_codes import ExitCode
from pher_msgs_py.node_lifecycle import run_node
from pher_msgs_py.parameters import positive_float_parameter, sim_id_list
from pher_msgs_py.qos_profiles import LATCHED_QOS, LEARNER_STATS_QOS, STATS_QOS, STEP_QOS
from pher_msgs_py.ros_env import ensure_ros_isolation
from pher_msgs_py.ros_messages import host_counts_to_msg, to_msg
from pher_msgs_py.stack_key import load_stack_key
from pher_msgs_py.topics import (
    DIAGNOSTICS_TOPIC,
    LEARNER_HOSTS_TOPIC,
    LEARNER_NODE_NAME,
    LEARNER_STATS_TOPIC,
    POLICY_WEIGHTS_TOPIC,
    step_batch_topic,
    step_topic,
)
from pher_sim_node.envs import EnvRef, make_env

SWITCH_INTERVAL_S = 0.0005
LEARNER_STEP_QOS = QoSProfile(
    history=STEP_QOS.history, depth=1000, reliability=STEP_QOS.reliability, durability=STEP_QOS.durability
)
"""STEP_QOS with a deeper reader history (20 FetchPush episodes per sim): a reliable keep_last reader
that falls behind loses the oldest records, e.g. while the learner builds its core at start-up."""


class LearnerNode(Node):
    def __init__(self) -> None:
        super().__init__(LEARNER_NODE_NAME, start_parameter_services=False)
        self.log: Any = self.get_logger()  # type: ignore[no-untyped-call]
        self.config = declare_learner_config(self)
        check_env_id(self.config.train.env_id, "train.env_id", self.config.train.env_module)  # the env sims must run
        self.sim_ids = sim_id_list(self, "sim_ids")
        self.eval_sim_ids = sim_id_list(self, "eval_sim_ids")
        self.run_id = run_id_parameter(self)
        self.host_label = host_label_parameter(self)
        self.episodes_per_host: Counter[str] = Counter()
        out_dir = str(self.declare_parameter("out_dir", "").value)
        self.out_dir = Path(out_dir) if out_dir else None
        self.resume = bool(self.declare_parameter("resume", False).value)
        self.settings = LoopSettings(
            weights_interval=int(self.declare_parameter("weights_interval", 0).value),
            checkpoint_period_s=float(self.declare_parameter("checkpoint_period_s", 120.0).value),
            eval_round_timeout_s=float(self.declare_parameter("eval_round_timeout_s", 10.0).value),
        )
        stats_period = positive_float_parameter(self, "stats_period_s", 0.5)
        self.resume_state: dict[str, Any] | None = None
        if self.resume:
            if self.out_dir is None:
                raise ConfigError("resume:=true needs out_dir (the run folder holding checkpoint.pt)")
            self.resume_state = load_checkpoint(self.out_dir / CHECKPOINT_NAME)
            saved = unflatten_recorded(type(self.config), self.resume_state["config"])
            # the run's own config wins, except that train.epochs may be raised
            self.config = unflatten(type(self.config), {"train.epochs": self.config.train.epochs}, base=saved)
        torch.set_num_threads(self.config.train.torch_threads)
        self.weights_publisher = self.create_publisher(UInt8MultiArray, POLICY_WEIGHTS_TOPIC, LATCHED_QOS)
        self.weights_key = load_stack_key()  # signs the weights (pher_msgs_py.stack_key) when set
        self.stats_publisher = self.create_publisher(Float64MultiArray, LEARNER_STATS_TOPIC, LEARNER_STATS_QOS)
        self.hosts_publisher = self.create_publisher(Float64MultiArray, LEARNER_HOSTS_TOPIC, STATS_QOS)
        self.specs: dict[str, EnvSpec] = {}
        self._spec_json: dict[str, str] = {}
        self.codecs: dict[str, StepCodec] = {}
        self.assembler: EpisodeAssembler | None = None
        self.loop: LearnerLoop | None = None
        self.malformed_records = 0
        self.republished_ignored = 0
        self.records_received = 0
        self._last_record: dict[str, StepRecord] = {}
        self.stop = threading.Event()
        self.thread: threading.Thread | None = None
        self.sims = SimDiscovery(self, self._on_spec, run_prefix(self.run_id))
        self.batches = self.sims.batches
        self.sims.watch_all([*self.sim_ids, *self.eval_sim_ids])
        if not self.sim_ids:
            self.sims.start_discovering()
        self.create_timer(stats_period, self._publish_stats)
        self.create_timer(10.0, self._log_progress)
        self.create_timer(2.0, self._drop_vanished_sims)
        self.drops = DropCounters()  # step records never received, per sim topic (pher_msgs_py.drops)
        self.diagnostics_publisher = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        self.create_timer(1.0, self._publish_diagnostics)

    # -- sims ------------------------------------------------------------------------------------
    def _drop_vanished_sims(self) -> None:
        """A sim (host) gone from the graph costs only its open episode: dropped, counted as incomplete."""
        if self.assembler is None:
            return
        for sim_id in self.assembler.open_sims():
            spec = self.specs.get(sim_id)
            topic = step_batch_topic(spec.batch) if spec is not None and spec.batch else step_topic(sim_id)
            if self.count_publishers(topic) == 0:
                self.assembler.drop_open(sim_id)
                self.log.warning(f"{sim_id} left the graph: its open episode is dropped")

    def _on_spec(self, sim_id: str, message: String) -> None:
        if sim_id in self.specs:
            if message.data != self._spec_json.get(sim_id) and self.assembler is not None:
                # Respawned (run_stack gives it a new seed) or re-seeded (RosGoalEnv.reset(seed=...)): its
                # episode ids may start again, its open episode stays (EpisodeAssembler.restart_sim).
                self._spec_json[sim_id] = message.data
                self.assembler.restart_sim(sim_id)
                self.log.info(f"{sim_id} re-announced its spec (respawned or re-seeded)")
            return
        try:
            spec = EnvSpec.from_msg(message)
        except ContractError as error:
            self.log.error(f"ignoring {sim_id}: bad spec: {error}")
            return
        if spec.env_id != self.config.train.env_id:  # the run's checkpoint and exports name train.env_id
            self.log.error(
                f"ignoring {sim_id}: it runs {spec.env_id}, this learner trains {self.config.train.env_id} "
                f"(train.env_id)"
            )
            return
        if self.specs:
            first = next(iter(self.specs.values()))
            if (spec.env_id, spec.sizes, spec.max_episode_steps) != (
                first.env_id,
                first.sizes,
                first.max_episode_steps,
            ):
                self.log.error(f"ignoring {sim_id}: {spec.env_id} differs from {first.env_id}")
                return
        if self.loop is None and not self._start_training(spec):
            return
        self.specs[sim_id] = spec
        self.codecs[sim_id] = StepCodec(spec)
        self._spec_json[sim_id] = message.data
        if spec.batch:
            self._join_batch(spec)
            return
        topic = step_topic(sim_id)
        self.create_subscription(
            Float64MultiArray,
            topic,
            functools.partial(self._on_step, sim_id),
            LEARNER_STEP_QOS,
            event_callbacks=SubscriptionEventCallbacks(
                message_lost=lambda event: self.drops.on_message_lost(topic, event.total_count_change)  # type: ignore[attr-defined]
            ),
        )
        self.log.info(f"listening to {sim_id} ({'eval' if sim_id in self.eval_sim_ids else 'training'})")

    def _start_training(self, spec: EnvSpec) -> bool:
        """Build the learning core for the first sim's spec; False (the sim ignored) if its sizes are not the
        local env's (another gymnasium-robotics version on a sim host, say)."""
        env = make_env(EnvRef(spec.env_id, spec.env_module), spec.max_episode_steps)  # the sim's env, as its spec says
        info = task_info(env)
        if (info.dims.observation, info.dims.goal, info.dims.action) != (
            spec.observation_size, spec.goal_size, spec.action_size
        ):  # fmt: skip
            env.close()
            self.log.error(f"ignoring {spec.sim_id}: its spec sizes {spec.sizes} differ from the local "
                           f"{spec.env_id}'s {info.dims}")  # fmt: skip
            return False
        self._env = env  # keeps compute_reward's env alive
        core = LearnerCore(self.config, info.dims, spec.max_episode_steps, info.compute_reward, self.config.train.seed,
                           info.reward_bounds)  # fmt: skip
        self.log.info(f"TD target clip {core.agent.target_bounds} (ddpg.target_clip "
                      f"{self.config.ddpg.target_clip.value}, reward bounds {info.reward_bounds})")  # fmt: skip
        self.assembler = EpisodeAssembler(expected_steps=spec.max_episode_steps)
        self.loop = LearnerLoop(self.config, core, self._publish_weights, self.out_dir, self.settings)
        self.loop.dropped_episodes = lambda: self.assembler.counters.dropped_total if self.assembler else 0
        if self.resume_state is not None:
            self.loop.load_state_dict(self.resume_state)
            self.log.info(f"resumed at epoch {self.loop.epoch}, {core.updates} updates")
            self.resume_state = None
        if self.out_dir is not None:
            self.out_dir.mkdir(parents=True, exist_ok=True)
        self.thread = threading.Thread(target=self.loop.run, args=(self.stop,), name="pher_training", daemon=True)
        self.thread.start()
        return True

    def _join_batch(self, spec: EnvSpec) -> None:
        """Hear a batched sim through its batch's one subscription (made with the batch's first sim)."""
        self.sims.join_batch(spec, self._subscribe_batch)
        self.log.info(
            f"listening to {spec.sim_id} ({'eval' if spec.sim_id in self.eval_sim_ids else 'training'}) "
            f"through batch {spec.batch}"
        )

    def _subscribe_batch(self, batch_id: str) -> None:
        topic = step_batch_topic(batch_id)
        self.create_subscription(
            Float64MultiArray, topic, functools.partial(self._on_step_batch, batch_id), LEARNER_STEP_QOS,
            event_callbacks=SubscriptionEventCallbacks(
                message_lost=lambda event: self.drops.on_message_lost(topic, event.total_count_change)  # type: ignore[attr-defined]
            ),
            raw=True,
        )  # fmt: skip

    # -- step stream ----------------------------------------------------------------------------
    def _on_step_batch(self, batch_id: str, message: bytes) -> None:
        """A serialized step batch: every record through the per-sim path; an invalid batch counts as one
        malformed record (it is rejected whole)."""
        try:
            records = self.batches[batch_id].records(message)
        except ContractError:
            self.records_received += 1
            self.malformed_records += 1
            return
        for sim_id, decoded in records:
            self.records_received += 1
            self._on_record(sim_id, decoded.to_record())

    def _on_step(self, sim_id: str, message: Float64MultiArray) -> None:
        self.records_received += 1
        try:
            record = self.codecs[sim_id].record(message)
        except ContractError:
            self.malformed_records += 1
            return
        self._on_record(sim_id, record)

    def _on_record(self, sim_id: str, record: StepRecord) -> None:
        assert self.assembler is not None and self.loop is not None
        # records never received, by their (episode, step) ids: the EventsExecutor gives no sequence numbers
        self.drops.observe_step(
            step_topic(sim_id), self.specs[sim_id].max_episode_steps, record.episode, record.step, record.done
        )
        last = self._last_record.get(sim_id)
        if last is not None and (last.episode, last.step) == (record.episode, record.step) and last.equals(record):
            self.republished_ignored += 1  # a lockstep republish (timeout): the same record again
            return
        self._last_record[sim_id] = record
        assembled = self.assembler.add(sim_id, record)
        if assembled is None:
            return
        if sim_id in self.eval_sim_ids:
            self.loop.submit_eval(bool(assembled.episode.is_success[-1]))
        else:
            self.episodes_per_host[sim_host(sim_id, self.run_id, self.config.train.env_id, self.host_label)] += 1
            self.loop.submit_training(assembled.episode)

    def _publish_weights(self, payload: WeightsPayload) -> None:
        self.weights_publisher.publish(to_msg(payload, self.weights_key, self.run_id))

    def dropped(self) -> dict[str, int]:
        counts = {reason.value: n for reason, n in self.assembler.counters.dropped.items()} if self.assembler else {}
        counts["malformed"] = counts.get("malformed", 0) + self.malformed_records
        return counts

    def _publish_stats(self) -> None:
        if self.loop is not None:
            self.stats_publisher.publish(to_msg(self.loop.stats(self.dropped())))
            self.hosts_publisher.publish(host_counts_to_msg(self.episodes_per_host))

    def _publish_diagnostics(self) -> None:
        array = DiagnosticArray(status=[self.drops.status(LEARNER_NODE_NAME, str(os.getpid()))])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_publisher.publish(array)

    def _log_progress(self) -> None:
        if self.loop is None or self.assembler is None:
            return
        counters = self.assembler.counters
        self.log.info(
            f"records {self.records_received} (republished {self.republished_ignored}, malformed "
            f"{self.malformed_records}), episodes stored {self.loop.episodes_stored} queued {self.loop.queued_episodes} "
            f"dropped {self.dropped()} assembled {counters.stored}, updates {self.loop.core.updates}, "
            f"epoch {self.loop.epoch}/{self.loop.boundaries}, weights v{self.loop.weights_version}, "
            f"test episodes {self.loop.test_episodes}, training episodes per host {dict(self.episodes_per_host)}"
        )

    def shutdown(self) -> None:
        """Stop the training thread (it writes the final checkpoint) and publish the last stats."""
        self.stop.set()
        if self.loop is not None:
            self.loop.wake()
        if self.thread is not None:
            self.thread.join(timeout=120.0)
        if self.loop is not None:
            self.log.info(
                f"stopped: epoch {self.loop.epoch}, {self.loop.core.updates} updates, "
                f"{self.loop.episodes_stored} episodes, checkpoint in {self.out_dir}"
            )


def main(argv: Sequence[str] | None = None) -> int:
    ensure_ros_isolation()
    # The training thread holds the GIL between torch kernels; a short switch interval lets the
    # executor thread take step records promptly (the default 5 ms starves it: records pile up).
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    stop = stop_on_signals()
    rclpy.init(args=list(argv) if argv is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)

    def run(node: LearnerNode) -> int:
        executor = make_executor()
        executor.add_node(node)
        while ok() and not stop.is_set():
            executor.spin_once(timeout_sec=0.2)
        return ExitCode.OK

    return run_node(
        "pher_learner_node", LearnerNode, run,
        config_errors=(CheckpointError, FrontDoorError, *NODE_CONFIG_ERRORS),
        finish=LearnerNode.shutdown,  # the training thread writes the final checkpoint
        destroy=LearnerNode.destroy_node, shutdown=try_shutdown,
    )  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
