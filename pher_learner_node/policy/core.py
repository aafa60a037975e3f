"""The policy node's ROS-free core: decode step records, batch, act, encode commands, load weights.

Per served sim the core holds a :class:`~pher_learner_node.step_codec.StepCodec` built from the sim's
spec, which slices out what acting needs (episode, step, observation, desired goal, done); a message
that does not match the spec raises :class:`~pher_msgs_py.ContractError`, is counted and never answered.

Acting (``a`` for every pending record, one batch per mode):

    warm-up (no weights loaded yet):  a ~ U[-1, 1]^action                      (both modes)
    TRAIN:  a = clip(π(ô, ĝ) + noise_eps N(0, I), -1, 1), replaced by U[-1, 1] w.p. random_eps
    EVAL:   a = π(ô, ĝ)                                                      (deterministic)

π runs in numpy (:class:`~pher_learner_node.policy.numpy_actor.NumpyActor`): the weights are validated
against :func:`~pher_learner_node.agent.actor_tensors.actor_tensor_manifest` (names, shapes, dtypes,
finiteness, std > 0) and copied as float32 matrices, because a 3x256 torch forward of one row costs ~3x
more than the numpy one and this path sits in the lockstep loop. The result equals
``ActorPolicy.act(explore=False)`` to float32 rounding (tested). The core never imports torch.

Evaluation rounds. Eval sims are answered only inside a round: the learner asks for round ``r`` of
``n`` episodes with the weights metadata ``eval_round = r``, ``eval_episodes = n``; the payload that
first carries a new ``r`` becomes the eval snapshot. The core admits the next ``n`` eval episodes
(counted at their step 0) and holds every other eval step 0 unanswered (the lockstep sim waits), so
each round's episodes are driven by one fixed set of weights while training goes on.

Standalone (:meth:`PolicyCore.serve_fixed`, the policy node's ``policy_file`` mode): one fixed actor
(an exported ONNX file or a checkpoint, :mod:`pher_learner_node.policy.file`) serves every sim in EVAL
mode; every episode is admitted (no rounds, no learner, no weights topic).

End of training: a payload with metadata ``training_done = 1`` holds every new training episode.

A learner listening (``learner_listening``, the policy node's ``wait_for_learner``): when it is a set, a training
sim's step 0 is admitted only if the sim is in it, i.e. a live learner subscribes to the sim's step stream. The
node refreshes the set from the ROS graph and the learner's liveliness, and re-admits held records when a sim
joins it. So no training episode is acted while no learner could store it: at start-up, before the learner
subscribed, and while a crashed learner is respawned (such episodes were lost, uncounted). None (the core's
default) admits regardless.

Throttle (``max_backlog_episodes`` > 0): the learner's weights metadata carries ``backlog_episodes``
(episodes received but not yet stored and trained on). While ``backlog + finished ≥ max_backlog``,
where ``finished`` counts the training episodes this policy finished since that payload, a training
sim's step 0 is held, so rollouts cannot run arbitrarily far ahead of the updates. The hold ends with
the next payload, or after ``THROTTLE_TIMEOUT_S`` without one (episodes the learner never receives,
e.g. before it subscribed, never produce a payload; the timeout keeps that from stalling the run).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np
import numpy.typing as npt

from pher_learner_node.agent.actor_tensors import TensorManifest, actor_tensor_manifest, validate_actor_tensors
from pher_learner_node.config import LearnerConfig
from pher_learner_node.episode import EpisodeDims
from pher_learner_node.policy.file import ActorFunction
from pher_learner_node.policy.numpy_actor import NumpyActor
from pher_learner_node.step_codec import StepCodec, StepView
from pher_msgs_py import ContractError, EnvSpec, PolicyStats, WeightsPayload
from pher_msgs_py.fast_codec import DecodedStep
from pher_msgs_py.labelled import LabelledArray, MultiArray

FloatArray = npt.NDArray[np.float64]
THROTTLE_TIMEOUT_S = 2.0


class PolicyMode(Enum):
    """How a sim is served."""

    TRAIN = "train"
    """Exploring behaviour policy; the sim's episodes are training data."""
    EVAL = "eval"
    """Deterministic π, only inside evaluation rounds."""


class RejectReason(Enum):
    """Why an incoming message was not used."""

    MALFORMED_STEP = "malformed_step"
    UNKNOWN_SIM = "unknown_sim"
    MALFORMED_WEIGHTS = "malformed_weights"
    MISMATCHED_WEIGHTS = "mismatched_weights"
    STALE_WEIGHTS = "stale_weights"
    """Validly decoded (and signed) weights that do not order after the loaded ones (``WeightsPayload.order``):
    a replayed payload (the loaded one or an older one, recorded and published again), a late one, or one of a
    learner older than the loaded one's."""


@dataclass
class PolicyCounters:
    commands_sent: int = 0
    batches: int = 0
    batch_rows: int = 0
    weights_loaded: int = 0
    weights_rejected: int = 0
    weights_version: int = 0
    rejected: dict[RejectReason, int] = field(default_factory=lambda: dict.fromkeys(RejectReason, 0))
    training_episodes_finished: int = 0
    eval_episodes_admitted: int = 0
    held_step0: int = 0


class LatencyWindow:
    """The last ``size`` per-step latencies (record received → command handed to the publisher)."""

    def __init__(self, size: int = 2048) -> None:
        self.values: deque[float] = deque(maxlen=size)

    def add(self, seconds: float) -> None:
        self.values.append(seconds)

    def mean_ms(self) -> float:
        return float(np.mean(self.values)) * 1e3 if self.values else math.nan

    def p99_ms(self) -> float:
        return float(np.percentile(np.asarray(self.values), 99)) * 1e3 if self.values else math.nan


class PolicyCore:
    """Serves many sims; see the module docstring."""

    def __init__(
        self,
        config: LearnerConfig,
        seed: int,
        max_backlog_episodes: int = 0,
        weights_key: bytes | None = None,
        run_id: str = "",
    ) -> None:
        if max_backlog_episodes < 0:
            raise ValueError(f"max_backlog_episodes must be >= 0, got {max_backlog_episodes}")
        self.config = config
        self.weights_key = weights_key
        """With a key, only weights signed with it load (pher_msgs_py.stack_key); others count as malformed."""
        self.run_id = run_id
        """The run whose weights the key's tags must be bound to (``""``: a single-host run)."""
        self.rng = np.random.default_rng(seed)
        self.max_backlog_episodes = max_backlog_episodes
        self.codecs: dict[str, StepCodec] = {}
        self.modes: dict[str, PolicyMode] = {}
        self.dims: EpisodeDims | None = None
        self.manifest: TensorManifest | None = None
        """The tensors a weights payload must hold (set with the first sim's sizes)."""
        self.train_actor: ActorFunction | None = None
        self.eval_actor: ActorFunction | None = None
        self.fixed_actor: ActorFunction | None = None
        """Set by :meth:`serve_fixed`: the standalone policy, every eval episode admitted."""
        self.counters = PolicyCounters()
        self.latency = LatencyWindow()
        self.pending: dict[str, StepView] = {}
        self.held: dict[str, StepView] = {}
        self.eval_round = 0
        self.eval_remaining = 0
        self._eval_admitted: dict[str, int] = {}
        self.training_done = False
        """The learner stored its last training episode (weights metadata ``training_done``)."""
        self.loaded_order: tuple[int, int] | None = None
        """``WeightsPayload.order`` of the loaded weights; a payload not newer is rejected as stale."""
        self._backlog: int | None = None
        self._finished_since_payload = 0
        self._payload_time_s = 0.0
        self._now_s = 0.0
        self.learner_listening: set[str] | None = None
        """The training sims whose step stream a learner subscribes to; None: do not wait for a learner."""

    # -- sims ------------------------------------------------------------------------------------
    def add_sim(self, spec: EnvSpec, mode: PolicyMode) -> None:
        """Serve ``spec.sim_id``; every sim must have the same vector sizes (one network)."""
        dims = EpisodeDims(spec.observation_size, spec.goal_size, spec.action_size)
        if self.dims is None:
            self.dims = dims
            self.manifest = actor_tensor_manifest(self.config.network, dims)
        elif dims != self.dims:
            raise ValueError(f"sim {spec.sim_id} has sizes {dims}, the policy serves {self.dims}")
        if any(low != -1.0 for low in spec.action_low) or any(high != 1.0 for high in spec.action_high):
            raise ValueError(f"sim {spec.sim_id}: the actor outputs [-1, 1], the spec bounds differ")
        self.codecs[spec.sim_id] = StepCodec(spec)
        self.modes[spec.sim_id] = mode

    def serve_fixed(self, actor: ActorFunction) -> None:
        """Standalone mode: ``actor`` answers every (EVAL) sim, every episode; weights payloads are ignored."""
        self.fixed_actor = actor
        self.train_actor = actor
        self.eval_actor = actor

    # -- steps -----------------------------------------------------------------------------------
    def on_step(self, sim_id: str, message: MultiArray | bytes, received_s: float) -> None:
        """Decode and queue the record for acting (or hold it, or count it as rejected); ``message`` may be
        the serialized bytes of a raw subscription."""
        codec = self.codecs.get(sim_id)
        if codec is None:
            self.counters.rejected[RejectReason.UNKNOWN_SIM] += 1
            return
        try:
            view = codec.decode(message, received_s)
        except ContractError:
            self.counters.rejected[RejectReason.MALFORMED_STEP] += 1
            return
        self.on_view(view)

    def on_decoded(self, sim_id: str, decoded: DecodedStep, received_s: float) -> None:
        """A record already decoded and checked (one of a step batch's, :mod:`pher_msgs_py.batch_codec`)."""
        if sim_id not in self.codecs:
            self.counters.rejected[RejectReason.UNKNOWN_SIM] += 1
            return
        self.on_view(StepView.of(sim_id, decoded, received_s))

    def on_view(self, view: StepView) -> None:
        """Queue a decoded record for acting, hold it, or drop it (see the module docstring)."""
        sim_id, received_s = view.sim_id, view.received_s
        self._now_s = received_s
        if view.done:
            if self.modes[sim_id] is PolicyMode.TRAIN:
                self.counters.training_episodes_finished += 1
                self._finished_since_payload += 1
            self.pending.pop(sim_id, None)
            return
        if view.step == 0 and not self._admit(view):
            self.held[sim_id] = view
            self.counters.held_step0 += 1
            return
        if self.modes[sim_id] is PolicyMode.EVAL and self._eval_admitted.get(sim_id) != view.episode:
            return  # the rest of an eval episode that began outside a round
        held = self.held.get(sim_id)
        if held is not None and (view.episode, view.step) > (held.episode, held.step):
            del self.held[sim_id]  # the sim has moved on: its held record is stale
        self.pending[sim_id] = view

    def _admit(self, view: StepView) -> bool:
        """May a new episode start on this sim now?"""
        if self.modes[view.sim_id] is PolicyMode.EVAL:
            if self._eval_admitted.get(view.sim_id) == view.episode:
                return True  # a republished step 0 of an admitted episode
            if self.fixed_actor is not None:
                self.counters.eval_episodes_admitted += 1
                self._eval_admitted[view.sim_id] = view.episode
                return True
            if self.eval_remaining <= 0 or self.eval_actor is None:
                return False
            self.eval_remaining -= 1
            self.counters.eval_episodes_admitted += 1
            self._eval_admitted[view.sim_id] = view.episode
            return True
        if self.learner_listening is not None and view.sim_id not in self.learner_listening:
            return False
        return not (self.training_done or self.throttled())

    def throttled(self) -> bool:
        if self.max_backlog_episodes == 0 or self._backlog is None:
            return False
        if self._now_s - self._payload_time_s > THROTTLE_TIMEOUT_S:
            return False
        return self._backlog + self._finished_since_payload >= self.max_backlog_episodes

    def release_held(self) -> None:
        """Re-admit held step-0 records (after new weights / a new eval round)."""
        for sim_id, view in list(self.held.items()):
            if self._admit(view):
                del self.held[sim_id]
                self.pending[sim_id] = view

    def act_pending(self, serialized: bool = False) -> list[tuple[str, LabelledArray | bytes, float]]:
        """Commands for every pending record: ``(sim_id, message, received_s)``; one batch per mode.

        ``serialized``: each message is the command's CDR bytes (for a raw publish), not the command's fields as a
        :class:`~pher_msgs_py.labelled.LabelledArray` (``pher_msgs_py.ros_messages.to_msg`` makes the message)."""
        out: list[tuple[str, LabelledArray | bytes, float]] = []
        for view, action in self.act_pending_actions():
            codec = self.codecs[view.sim_id]
            message = (codec.command_bytes if serialized else codec.command)(view.episode, view.step, action)
            out.append((view.sim_id, message, view.received_s))
        return out

    def act_pending_actions(self) -> list[tuple[StepView, npt.NDArray[Any]]]:
        """The action for every pending record, one actor batch per mode (the caller encodes the commands)."""
        if not self.pending:
            return []
        views = list(self.pending.values())
        self.pending.clear()
        out: list[tuple[StepView, npt.NDArray[Any]]] = []
        for mode in PolicyMode:
            group = [v for v in views if self.modes[v.sim_id] is mode]
            if not group:
                continue
            actions = self._actions(mode, group)
            self.counters.batches += 1
            self.counters.batch_rows += len(group)
            out.extend(zip(group, actions, strict=True))
        self.counters.commands_sent += len(out)
        return out

    def _actions(self, mode: PolicyMode, group: list[StepView]) -> npt.NDArray[Any]:
        assert self.dims is not None
        actor = self.eval_actor if mode is PolicyMode.EVAL else self.train_actor
        if actor is None:
            return self.rng.uniform(-1.0, 1.0, size=(len(group), self.dims.action))
        if len(group) == 1:  # one sim (the common case): views, not np.stack's copies
            observation, goal = group[0].observation[None, :], group[0].desired_goal[None, :]
        else:
            observation = np.stack([v.observation for v in group])
            goal = np.stack([v.desired_goal for v in group])
        action = actor(observation, goal).astype(np.float64)
        if mode is PolicyMode.TRAIN:
            eps = self.config.exploration
            action += eps.noise_eps * self.rng.standard_normal(action.shape)
            np.maximum(action, -1.0, out=action)  # clip to [-1, 1], without np.clip's per-call cost
            np.minimum(action, 1.0, out=action)
            use_random = self.rng.random(len(group)) < eps.random_eps
            if use_random.any():
                action[use_random] = self.rng.uniform(-1.0, 1.0, size=(int(use_random.sum()), self.dims.action))
        return action

    def record_latency(self, received_s: float, sent_s: float) -> None:
        self.latency.add(sent_s - received_s)

    # -- weights ---------------------------------------------------------------------------------
    def on_weights(self, message: MultiArray, now_s: float | None = None) -> bool:
        """Decode, check against the network and load; False (counted) on any problem."""
        if self.fixed_actor is not None:
            return False  # standalone: the policy file is the policy
        if self.manifest is None:
            return False  # no spec yet: the latched payload is re-read when the first sim is added
        try:
            payload = WeightsPayload.from_msg(message, self.weights_key, self.run_id)
        except ContractError:
            self.counters.weights_rejected += 1
            self.counters.rejected[RejectReason.MALFORMED_WEIGHTS] += 1
            return False
        return self.load_payload(payload, now_s)

    def load_payload(self, payload: WeightsPayload, now_s: float | None = None) -> bool:
        """Load ``payload`` unless it does not order after the loaded one (:attr:`WeightsPayload.order`: strictly
        newer only, so a replayed payload never loads again) or does not fit."""
        assert self.manifest is not None
        if self.loaded_order is not None and payload.order <= self.loaded_order:
            self.counters.weights_rejected += 1
            self.counters.rejected[RejectReason.STALE_WEIGHTS] += 1
            return False
        try:
            validate_actor_tensors(self.manifest, payload.tensors)
        except ValueError:
            self.counters.weights_rejected += 1
            self.counters.rejected[RejectReason.MISMATCHED_WEIGHTS] += 1
            return False
        self.loaded_order = payload.order
        self.train_actor = NumpyActor(payload.tensors, self.config.ddpg.observation_clip)
        self.counters.weights_loaded += 1
        self.counters.weights_version = payload.version
        metadata: Mapping[str, Any] = payload.metadata
        self.training_done = metadata.get("training_done") == 1
        backlog = metadata.get("backlog_episodes")
        if isinstance(backlog, int):
            self._backlog = backlog
            self._finished_since_payload = 0
            self._payload_time_s = self._now_s if now_s is None else now_s
        round_id = metadata.get("eval_round")
        episodes = metadata.get("eval_episodes")
        if isinstance(round_id, int) and isinstance(episodes, int) and round_id > self.eval_round:
            self.eval_round = round_id
            self.eval_remaining = max(0, episodes)
            self.eval_actor = self.train_actor
        self.release_held()
        return True

    # -- stats -----------------------------------------------------------------------------------
    def stats(self) -> PolicyStats:
        c = self.counters
        return PolicyStats(
            commands_sent=c.commands_sent,
            weights_version=c.weights_version,
            weights_loaded=c.weights_loaded,
            weights_rejected=c.weights_rejected,
            batches=c.batches,
            mean_batch_size=c.batch_rows / c.batches if c.batches else math.nan,
            latency_mean_ms=self.latency.mean_ms(),
            latency_p99_ms=self.latency.p99_ms(),
        )
