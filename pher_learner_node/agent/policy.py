"""Inference-only actor for the policy node (and the trainer's rollouts).

Tensor names (what :meth:`DDPG.policy_tensors` produces and :meth:`ActorPolicy.load_tensors`
accepts): ``actor.<parameter>`` (float32, e.g. ``actor.net.0.weight``) and
``observation_normalizer.mean|std``, ``goal_normalizer.mean|std`` (float64).

Behaviour (baselines): ``a = π(ô, ĝ)``; when exploring ``a ← clip(a + noise_eps N(0, I), -1, 1)``
and then, with probability random_eps per row, ``a ← U[-1, 1]^action``.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import numpy.typing as npt
import torch

from pher_learner_node.agent.actor_tensors import TensorManifest, actor_tensor_manifest, validate_actor_tensors
from pher_learner_node.agent.networks import Actor, actor_weight_tensors
from pher_learner_node.agent.normalizer import normalize
from pher_learner_node.config import ExplorationConfig, NetworkConfig
from pher_learner_node.episode import EpisodeDims

FloatArray = npt.NDArray[np.float64]
NORMALIZER_NAMES = ("observation_normalizer", "goal_normalizer")


class ActorPolicy:
    """Actor network + normalizer statistics + exploration, no optimizer."""

    def __init__(
        self,
        network: NetworkConfig,
        dims: EpisodeDims,
        exploration: ExplorationConfig,
        observation_clip: float = 5.0,
    ) -> None:
        self.dims = dims
        self.network = network
        self.exploration = exploration
        self.observation_clip = observation_clip
        self.actor = Actor(dims, network)
        self.actor.requires_grad_(False)
        self.actor.eval()
        self.statistics: dict[str, FloatArray] = {
            "observation_normalizer.mean": np.zeros(dims.observation),
            "observation_normalizer.std": np.ones(dims.observation),
            "goal_normalizer.mean": np.zeros(dims.goal),
            "goal_normalizer.std": np.ones(dims.goal),
        }

    def expected_tensor_shapes(self) -> TensorManifest:
        """Name → (shape, dtype) of every tensor :meth:`load_tensors` requires
        (:func:`~pher_learner_node.agent.actor_tensors.actor_tensor_manifest`)."""
        return actor_tensor_manifest(self.network, self.dims)

    def tensors(self) -> dict[str, npt.NDArray[np.generic]]:
        """The loaded weights and statistics, named as :meth:`load_tensors` takes them (copies)."""
        named = actor_weight_tensors(self.actor)
        named.update({name: value.copy() for name, value in self.statistics.items()})
        return named

    def load_tensors(self, tensors: Mapping[str, npt.NDArray[np.generic]]) -> None:
        """Replace weights and statistics; on any mismatch raise ValueError naming the tensor and
        keep the previous weights (everything is validated before anything is written)."""
        expected = self.expected_tensor_shapes()
        validate_actor_tensors(expected, tensors)
        state = {
            name[len("actor.") :]: torch.from_numpy(np.array(tensors[name], copy=True))
            for name in expected
            if name.startswith("actor.")
        }
        self.actor.load_state_dict(state)
        for name in self.statistics:
            self.statistics[name] = np.array(tensors[name], dtype=np.float64, copy=True)

    def network_input(self, observation: npt.ArrayLike, desired_goal: npt.ArrayLike) -> torch.Tensor:
        """``[ô, ĝ]`` as a float32 tensor ``[B, obs + goal]``."""
        stats, clip = self.statistics, self.observation_clip
        obs = np.asarray(observation, dtype=np.float64).reshape(-1, self.dims.observation)
        goal = np.asarray(desired_goal, dtype=np.float64).reshape(-1, self.dims.goal)
        if obs.shape[0] != goal.shape[0]:
            raise ValueError(f"{obs.shape[0]} observations but {goal.shape[0]} goals")
        inputs = np.concatenate(
            [
                normalize(obs, stats["observation_normalizer.mean"], stats["observation_normalizer.std"], clip),
                normalize(goal, stats["goal_normalizer.mean"], stats["goal_normalizer.std"], clip),
            ],
            axis=1,
        )
        return torch.from_numpy(inputs)

    def act(
        self,
        observation: npt.ArrayLike,
        desired_goal: npt.ArrayLike,
        explore: bool,
        rng: np.random.Generator | None = None,
    ) -> npt.NDArray[np.float32]:
        """Actions ``[B, action]`` in [-1, 1] (see the module docstring for exploration)."""
        with torch.no_grad():
            action = self.actor(self.network_input(observation, desired_goal)).numpy().astype(np.float64)
        if explore:
            if rng is None:
                raise ValueError("act(explore=True) needs an rng")
            eps = self.exploration
            action = np.clip(action + eps.noise_eps * rng.standard_normal(action.shape), -1.0, 1.0)
            random_action = rng.uniform(-1.0, 1.0, size=action.shape)
            use_random = rng.random(action.shape[0]) < eps.random_eps
            action = np.where(use_random[:, None], random_action, action)
        result: npt.NDArray[np.float32] = action.astype(np.float32)
        return result

    def random_actions(self, batch: int, rng: np.random.Generator) -> npt.NDArray[np.float32]:
        """Uniform random actions (the warm-up policy before any weights arrive)."""
        return rng.uniform(-1.0, 1.0, size=(batch, self.dims.action)).astype(np.float32)
