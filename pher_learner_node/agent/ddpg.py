"""DDPG for goal-conditioned sparse rewards, with HER's settings (baselines).

One update on a batch (ô, ĝ normalized and clipped; w the IS weights):

    y      = clip(r + γ Q'(x', π'(x')), r_low/(1-γ), r_high/(1-γ))     (ddpg.clip_target, ddpg.target_clip)
    δ      = y - Q(x, a)
    L_Q    = mean(w δ²)
    L_π    = -mean(Q(x, π(x))) + λ mean(π(x)²)          λ = action_l2
    θ'     ← polyak θ' + (1 - polyak) θ                  every target_update_interval updates

with ``[r_low, r_high]`` the env's reward bounds (``[-1, 0]`` for the paper's sparse rewards, so the clip is
``[-1/(1-γ), 0]``; see :class:`~pher_learner_node.config.TargetClip`). δ is returned for the priority update. The forward and backward passes run in the arithmetic of
``ddpg.matmul_precision`` (:mod:`pher_learner_node.agent.precision`); the optimizer steps, the
losses, δ and the polyak update are float32 in every setting. ``ddpg.update_path`` picks autograd
or the hand-written gradients of :mod:`pher_learner_node.agent.fused_update` (same losses).
"""

from __future__ import annotations

import copy
import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt
import torch

from pher_learner_node.agent import fused_update
from pher_learner_node.agent.native_bf16 import native_bf16
from pher_learner_node.agent.networks import Actor, Critic, actor_weight_tensors
from pher_learner_node.agent.normalizer import Normalizer
from pher_learner_node.agent.precision import emulation_warning, update_precision
from pher_learner_node.config import DDPGConfig, MatmulPrecision, NetworkConfig, UpdatePath
from pher_learner_node.episode import EpisodeDims
from pher_learner_node.replay.her import TransitionBatch

FloatArray = npt.NDArray[np.float64]
PAPER_REWARD_BOUNDS = (-1.0, 0.0)
"""The sparse {-1, 0} reward of the paper's envs: the reward bounds an agent assumes unless told others."""


class DDPG:
    """Actor, critic, their targets, optimizers and the observation/goal normalizers."""

    def __init__(
        self,
        config: DDPGConfig,
        network: NetworkConfig,
        dims: EpisodeDims,
        reward_bounds: tuple[float, float] | None = PAPER_REWARD_BOUNDS,
    ) -> None:
        warning = emulation_warning(config.matmul_precision, native_bf16())
        if warning is not None:
            warnings.warn(warning, RuntimeWarning, stacklevel=2)
        self.config = config
        self.dims = dims
        self.target_bounds = config.target_bounds(reward_bounds)
        """The TD target's clip interval (None: no clip), from the env's ``reward_bounds``."""
        self.actor = Actor(dims, network)
        self.critic = Critic(dims, network)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=config.actor_lr, fused=True)
        self.critic_optimizer = torch.optim.Adam(self.critic.parameters(), lr=config.critic_lr, fused=True)
        self.observation_normalizer = Normalizer(dims.observation, config.normalizer_eps, config.observation_clip)
        self.goal_normalizer = Normalizer(dims.goal, config.normalizer_eps, config.observation_clip)
        self._target_casts: tuple[fused_update.Casts, fused_update.Casts] | None = None
        """The target networks' parameters in the fused path's compute dtype; dropped whenever the
        targets change (update_targets, load_state_dict)."""

    def network_input(self, observation: npt.NDArray[Any], goal: npt.NDArray[Any]) -> torch.Tensor:
        """``[ô, ĝ]`` float32."""
        inputs = np.concatenate(
            [self.observation_normalizer.normalize(observation), self.goal_normalizer.normalize(goal)], axis=1
        )
        return torch.from_numpy(inputs)

    def update(self, batch: TransitionBatch) -> tuple[dict[str, float], FloatArray]:
        """One critic and one actor step; returns (metrics, δ per row)."""
        cfg = self.config
        inputs = self.network_input(batch.observation, batch.desired_goal)
        next_inputs = self.network_input(batch.next_observation, batch.desired_goal)
        action = torch.from_numpy(np.asarray(batch.action, dtype=np.float32))
        reward = torch.from_numpy(np.asarray(batch.reward, dtype=np.float32))
        weight = torch.from_numpy(np.asarray(batch.weight, dtype=np.float32))

        if cfg.update_path is UpdatePath.FUSED:
            critic_loss, td_error, q, actor_loss = self._fused_steps(inputs, next_inputs, action, reward, weight)
        else:
            with update_precision(cfg.matmul_precision):
                critic_loss, td_error, q = self._critic_step(inputs, next_inputs, action, reward, weight)
                actor_loss = self._actor_step(inputs)

        td = td_error.detach().numpy().astype(np.float64)
        metrics = {
            "critic_loss": float(critic_loss.detach()),
            "actor_loss": float(actor_loss.detach()),
            "mean_q": float(q.detach().mean()),
            "mean_abs_td": float(np.abs(td).mean()),
        }
        return metrics, td

    def _td_target(self, reward: torch.Tensor, next_q: torch.Tensor) -> torch.Tensor:
        """``y = r + γ Q'(x', π'(x'))``, clipped to :attr:`target_bounds` (if any)."""
        target = reward + self.config.gamma * next_q
        if self.target_bounds is not None:
            low, high = self.target_bounds
            target = target.clamp(low, high)
        return target

    def _critic_step(
        self,
        inputs: torch.Tensor,
        next_inputs: torch.Tensor,
        action: torch.Tensor,
        reward: torch.Tensor,
        weight: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One Adam step on ``L_Q = mean(w δ²)``; returns (L_Q, δ, Q)."""
        with torch.no_grad():
            target = self._td_target(reward, self.critic_target(next_inputs, self.actor_target(next_inputs)))
        q = self.critic(inputs, action)
        td_error = target - q
        critic_loss = (weight * td_error.square()).mean()
        self.critic_optimizer.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_optimizer.step()
        return critic_loss, td_error, q

    def _actor_step(self, inputs: torch.Tensor) -> torch.Tensor:
        """One Adam step on ``L_π = -mean(Q(x, π(x))) + λ mean(π²)`` with the critic frozen (its
        weights get no gradient); returns L_π."""
        self.critic.requires_grad_(False)
        try:
            pi = self.actor(inputs)
            actor_loss = -self.critic(inputs, pi).mean() + self.config.action_l2 * pi.square().mean()
            self.actor_optimizer.zero_grad(set_to_none=True)
            actor_loss.backward()
            self.actor_optimizer.step()
        finally:
            self.critic.requires_grad_(True)
        loss: torch.Tensor = actor_loss
        return loss

    def _fused_steps(
        self,
        inputs: torch.Tensor,
        next_inputs: torch.Tensor,
        action: torch.Tensor,
        reward: torch.Tensor,
        weight: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """The critic step, then the actor step on the updated critic, with hand-written gradients;
        returns (L_Q, δ, Q, L_π). bf32 keeps its oneDNN switch (float32 tensors) around both."""
        cfg = self.config
        dtype = torch.bfloat16 if cfg.matmul_precision is MatmulPrecision.BF16 else torch.float32
        switch = MatmulPrecision.BF32 if cfg.matmul_precision is MatmulPrecision.BF32 else MatmulPrecision.FP32
        if self._target_casts is None:
            self._target_casts = (
                fused_update.cast_layers(self.actor_target, dtype),
                fused_update.cast_layers(self.critic_target, dtype),
            )
        actor_target, critic_target = self._target_casts
        with update_precision(switch):
            next_action = torch.tanh(fused_update.forward(actor_target, next_inputs, dtype))
            next_q = fused_update.forward(critic_target, torch.cat([next_inputs, next_action], -1), dtype)
            target = self._td_target(reward, next_q.squeeze(-1))
            critic_loss, td_error, q, critic_grads = fused_update.critic_gradients(
                self.critic, target, inputs, action, weight, dtype
            )
            fused_update.apply(self.critic_optimizer, self.critic, critic_grads)
            actor_loss, actor_grads = fused_update.actor_gradients(
                self.actor, self.critic, inputs, cfg.action_l2, dtype
            )
            fused_update.apply(self.actor_optimizer, self.actor, actor_grads)
        return critic_loss, td_error, q, actor_loss

    def update_targets(self) -> None:
        """``θ' ← polyak θ' + (1 - polyak) θ`` for both target networks."""
        weight = 1.0 - self.config.polyak
        self._target_casts = None
        with torch.no_grad():
            for target, source in ((self.actor_target, self.actor), (self.critic_target, self.critic)):
                target_params: list[torch.Tensor] = list(target.parameters())
                source_params: list[torch.Tensor] = list(source.parameters())
                torch._foreach_lerp_(target_params, source_params, weight)

    def policy_tensors(self) -> dict[str, npt.NDArray[np.generic]]:
        """float32 actor weights + float64 normalizer mean/std, as :class:`ActorPolicy` loads them."""
        tensors = actor_weight_tensors(self.actor)
        for prefix, normalizer in (
            ("observation_normalizer", self.observation_normalizer),
            ("goal_normalizer", self.goal_normalizer),
        ):
            tensors[f"{prefix}.mean"] = normalizer.mean.astype(np.float64, copy=True)
            tensors[f"{prefix}.std"] = normalizer.std.astype(np.float64, copy=True)
        return tensors

    def state_dict(self) -> dict[str, object]:
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "actor_target": self.actor_target.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "actor_optimizer": self.actor_optimizer.state_dict(),
            "critic_optimizer": self.critic_optimizer.state_dict(),
            "observation_normalizer": self.observation_normalizer.state_dict(),
            "goal_normalizer": self.goal_normalizer.state_dict(),
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self._target_casts = None
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.actor_target.load_state_dict(state["actor_target"])
        self.critic_target.load_state_dict(state["critic_target"])
        self.actor_optimizer.load_state_dict(state["actor_optimizer"])
        self.critic_optimizer.load_state_dict(state["critic_optimizer"])
        self.observation_normalizer.load_state_dict(state["observation_normalizer"])
        self.goal_normalizer.load_state_dict(state["goal_normalizer"])
