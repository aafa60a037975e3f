"""The learning core shared by the in-process trainer and the ROS learner node.

    core = LearnerCore(config, dims, max_episode_steps, env.unwrapped.compute_reward, seed)
    core.add_episode(episode)          # store + update the normalizers
    metrics = core.update(40)          # sample, relabel, DDPG step, priorities, target schedule
    tensors = core.policy_tensors()    # for ActorPolicy.load_tensors / the weights topic

Normalizer statistics follow baselines: after storing an episode, its T transitions are passed
through the same goal relabelling as training batches (``replay.future_goal_p`` of them get a future
achieved goal, in modes that relabel) and the observations and goals of those samples update the running
statistics. All randomness comes from one numpy Generator seeded with ``seed`` (plus torch's
global generator, seeded here, for the network initialisation); both are in :meth:`state_dict`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt
import torch

from pher_learner_node.agent.ddpg import DDPG, PAPER_REWARD_BOUNDS
from pher_learner_node.config import LearnerConfig
from pher_learner_node.episode import Episode, EpisodeDims
from pher_learner_node.replay.her import ComputeReward, relabel_goals
from pher_learner_node.replay.replay import Replay

STATE_VERSION = 1
METRIC_NAMES = ("critic_loss", "actor_loss", "mean_q", "mean_abs_td")


class LearnerCore:
    """Replay + DDPG + counters; ROS-free."""

    def __init__(
        self,
        config: LearnerConfig,
        dims: EpisodeDims,
        max_episode_steps: int,
        compute_reward: ComputeReward,
        seed: int,
        reward_bounds: tuple[float, float] | None = PAPER_REWARD_BOUNDS,
    ) -> None:
        """``reward_bounds``: the env's (:attr:`pher_learner_node.training.rollout.TaskInfo.reward_bounds`), for the
        TD target's clip (``ddpg.target_clip``); None where unknown."""
        self.config = config
        self.dims = dims
        self.max_episode_steps = max_episode_steps
        self.rng = np.random.default_rng(seed)
        torch.manual_seed(seed)
        self.replay = Replay(config.replay, dims, max_episode_steps, compute_reward, self.rng)
        self.agent = DDPG(config.ddpg, config.network, dims, reward_bounds)
        self.updates = 0
        """Gradient updates done."""
        self.episodes = 0
        """Episodes added."""
        self.transitions_added = 0
        """Transitions added (including those since overwritten)."""

    @property
    def transitions_stored(self) -> int:
        return self.replay.transitions_stored

    def add_episode(self, episode: Episode) -> None:
        """Store ``episode`` (its transitions get the max priority) and update the normalizers."""
        self.replay.add_episode(episode)
        steps = episode.steps
        time = np.arange(steps, dtype=np.int64)
        relabel = (
            self.rng.random(steps) < self.config.replay.future_goal_p
            if self.config.replay.mode.relabels
            else np.zeros(steps, dtype=bool)
        )
        goals = relabel_goals(
            episode.achieved_goal[None], episode.desired_goal[None], np.zeros(steps, np.int64), time, relabel, self.rng
        )
        self.agent.observation_normalizer.update(episode.observation[:-1])
        self.agent.goal_normalizer.update(goals)
        self.episodes += 1
        self.transitions_added += steps

    def update(self, num_updates: int) -> dict[str, float]:
        """``num_updates`` DDPG updates; returns the mean of each metric (empty if 0 updates)."""
        if num_updates < 0:
            raise ValueError(f"num_updates must be >= 0, got {num_updates}")
        if num_updates and self.replay.transitions_stored == 0:
            raise ValueError("LearnerCore.update: no episode stored yet")
        totals = dict.fromkeys(METRIC_NAMES, 0.0)
        batch_size = self.config.ddpg.batch_size
        interval = self.config.ddpg.target_update_interval
        for _ in range(num_updates):
            beta = self.config.replay.beta(self.updates)
            batch = self.replay.sample(batch_size, beta)
            metrics, td_error = self.agent.update(batch)
            self.replay.update_priorities(batch, td_error)
            self.updates += 1
            if self.updates % interval == 0:
                self.agent.update_targets()
            for name in METRIC_NAMES:
                totals[name] += metrics[name]
        if num_updates == 0:
            return {}
        result = {name: value / num_updates for name, value in totals.items()}
        result["beta"] = self.config.replay.beta(self.updates)
        return result

    def policy_tensors(self) -> dict[str, npt.NDArray[np.generic]]:
        return self.agent.policy_tensors()

    def counters(self) -> dict[str, int]:
        return {
            "updates": self.updates,
            "episodes": self.episodes,
            "transitions_added": self.transitions_added,
            "transitions_stored": self.transitions_stored,
        }

    def state_dict(self) -> dict[str, object]:
        """Everything needed to continue bit-for-bit (networks, optimizers, normalizers, replay
        with priorities, counters, the numpy and torch RNG states)."""
        return {
            "version": STATE_VERSION,
            "agent": self.agent.state_dict(),
            "replay": self.replay.state_dict(),
            "updates": self.updates,
            "episodes": self.episodes,
            "transitions_added": self.transitions_added,
            "numpy_rng": self.rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        if state.get("version") != STATE_VERSION:
            raise ValueError(f"learner state version {state.get('version')!r}, expected {STATE_VERSION}")
        self.agent.load_state_dict(state["agent"])
        self.replay.load_state_dict(state["replay"])
        self.updates = int(state["updates"])
        self.episodes = int(state["episodes"])
        self.transitions_added = int(state["transitions_added"])
        self.rng.bit_generator.state = state["numpy_rng"]
        torch.set_rng_state(state["torch_rng"])
