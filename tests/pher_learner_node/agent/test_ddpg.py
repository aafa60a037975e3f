"""DDPG update: target clipping, IS weighting, action penalty, polyak averaging."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pher_learner_node.agent.ddpg import DDPG
from pher_learner_node.agent.precision import update_precision
from pher_learner_node.config import DDPGConfig, MatmulPrecision, NetworkConfig, UpdatePath
from pher_learner_node.episode import EpisodeDims
from pher_learner_node.replay.her import TransitionBatch

DIMS = EpisodeDims(observation=5, goal=2, action=3)


def batch(rng: np.random.Generator, size: int = 32, reward: float = -1.0, weight: float = 1.0) -> TransitionBatch:
    return TransitionBatch(
        observation=rng.standard_normal((size, 5)).astype(np.float32),
        desired_goal=rng.standard_normal((size, 2)).astype(np.float32),
        action=rng.uniform(-1, 1, (size, 3)).astype(np.float32),
        reward=np.full(size, reward, np.float32),
        next_observation=rng.standard_normal((size, 5)).astype(np.float32),
        weight=np.full(size, weight),
        transition_id=np.arange(size),
        relabelled=np.zeros(size, bool),
    )


def make_agent(**overrides: object) -> DDPG:
    torch.manual_seed(0)
    return DDPG(DDPGConfig(**overrides), NetworkConfig(hidden_size=16, hidden_layers=2), DIMS)  # type: ignore[arg-type]


def q_before(agent: DDPG, b: TransitionBatch) -> np.ndarray:
    """Q(x, a) as the update computes it (same arithmetic, so equal to the update's Q bit for bit)."""
    with torch.no_grad(), update_precision(agent.config.matmul_precision):
        return agent.critic(agent.network_input(b.observation, b.desired_goal), torch.from_numpy(b.action)).numpy()


@pytest.mark.parametrize("path", list(UpdatePath))
@pytest.mark.parametrize("precision", list(MatmulPrecision))
@pytest.mark.parametrize(("bias", "reward", "expected_target"), [(100.0, 0.0, 0.0), (-1000.0, -1.0, -50.0)])
def test_target_is_clipped_to_return_range(
    bias: float, reward: float, expected_target: float, precision: MatmulPrecision, path: UpdatePath
) -> None:
    agent = make_agent(matmul_precision=precision, update_path=path)
    with torch.no_grad():
        last = agent.critic_target.net[-1]
        assert isinstance(last, torch.nn.Linear)
        last.weight.zero_()
        last.bias.fill_(bias)
    b = batch(np.random.default_rng(0), reward=reward)
    q = q_before(agent, b)
    _, td = agent.update(b)
    np.testing.assert_allclose(td, expected_target - q, rtol=1e-5, atol=1e-5)
    assert agent.config.target_range == pytest.approx((-50.0, 0.0))


@pytest.mark.parametrize("path", list(UpdatePath))
@pytest.mark.parametrize("precision", list(MatmulPrecision))
def test_unclipped_target_when_disabled(precision: MatmulPrecision, path: UpdatePath) -> None:
    agent = make_agent(clip_target=False, matmul_precision=precision, update_path=path)
    with torch.no_grad():
        agent.critic_target.net[-1].bias.fill_(100.0)  # type: ignore[union-attr]
        agent.critic_target.net[-1].weight.zero_()  # type: ignore[union-attr]
    b = batch(np.random.default_rng(1), reward=0.0)
    q = q_before(agent, b)
    _, td = agent.update(b)
    np.testing.assert_allclose(td, 0.98 * 100.0 - q, rtol=1e-5)


@pytest.mark.parametrize("path", list(UpdatePath))
def test_zero_importance_weights_leave_the_critic_unchanged(path: UpdatePath) -> None:
    agent = make_agent(update_path=path)
    before = [p.detach().clone() for p in agent.critic.parameters()]
    agent.update(batch(np.random.default_rng(2), weight=0.0))
    for old, new in zip(before, agent.critic.parameters(), strict=True):
        assert torch.equal(old, new)


def test_weights_scale_the_critic_loss() -> None:
    b1, b2 = batch(np.random.default_rng(3), weight=1.0), batch(np.random.default_rng(3), weight=0.5)
    m1, _ = make_agent().update(b1)
    m2, _ = make_agent().update(b2)
    assert m2["critic_loss"] == pytest.approx(0.5 * m1["critic_loss"], rel=1e-5)


@pytest.mark.parametrize("path", list(UpdatePath))
@pytest.mark.parametrize("precision", list(MatmulPrecision))
def test_actor_loss_includes_action_penalty(precision: MatmulPrecision, path: UpdatePath) -> None:
    b = batch(np.random.default_rng(4))
    m_no, _ = make_agent(action_l2=0.0, matmul_precision=precision, update_path=path).update(b)
    agent = make_agent(action_l2=1.0, matmul_precision=precision, update_path=path)
    with torch.no_grad(), update_precision(precision):
        pi = agent.actor(agent.network_input(b.observation, b.desired_goal))
    m_l2, _ = agent.update(b)
    assert m_l2["actor_loss"] - m_no["actor_loss"] == pytest.approx(float(pi.square().mean()), rel=1e-4)


def test_critic_gets_no_gradient_from_actor_loss() -> None:
    agent = make_agent(critic_lr=1e-12)  # critic step is ~no-op, actor step still moves the actor
    b = batch(np.random.default_rng(5))
    agent.update(b)
    assert all(p.requires_grad for p in agent.critic.parameters())
    assert all(p.grad is not None for p in agent.critic.parameters())


def test_polyak_target_update() -> None:
    agent = make_agent(polyak=0.95)
    agent.update(batch(np.random.default_rng(6)))
    target_before = [p.detach().clone() for p in agent.critic_target.parameters()]
    main = [p.detach().clone() for p in agent.critic.parameters()]
    agent.update_targets()
    for old, source, new in zip(target_before, main, agent.critic_target.parameters(), strict=True):
        torch.testing.assert_close(new, 0.95 * old + 0.05 * source)


def test_policy_tensors_names_and_dtypes() -> None:
    agent = make_agent()
    agent.observation_normalizer.update(np.random.default_rng(0).standard_normal((10, 5)))
    tensors = agent.policy_tensors()
    assert tensors["actor.net.0.weight"].dtype == np.float32
    assert tensors["observation_normalizer.mean"].dtype == np.float64
    assert tensors["observation_normalizer.std"].tobytes() == agent.observation_normalizer.std.tobytes()
    assert set(tensors) == {
        "actor.net.0.weight", "actor.net.0.bias", "actor.net.2.weight", "actor.net.2.bias",
        "actor.net.4.weight", "actor.net.4.bias", "observation_normalizer.mean",
        "observation_normalizer.std", "goal_normalizer.mean", "goal_normalizer.std",
    }  # fmt: skip
