"""ActorPolicy: loading DDPG tensors, rejecting bad payloads, acting and exploring."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pher_learner_node.agent.ddpg import DDPG
from pher_learner_node.agent.policy import ActorPolicy
from pher_learner_node.config import DDPGConfig, ExplorationConfig, NetworkConfig
from pher_learner_node.episode import EpisodeDims

DIMS = EpisodeDims(observation=5, goal=2, action=3)
NETWORK = NetworkConfig(hidden_size=16, hidden_layers=2)


def trained_agent() -> DDPG:
    torch.manual_seed(1)
    agent = DDPG(DDPGConfig(), NETWORK, DIMS)
    rng = np.random.default_rng(0)
    agent.observation_normalizer.update(rng.normal(2.0, 3.0, (50, 5)))
    agent.goal_normalizer.update(rng.normal(-1.0, 0.5, (50, 2)))
    return agent


def test_loaded_policy_acts_like_the_agent_actor() -> None:
    agent = trained_agent()
    policy = ActorPolicy(NETWORK, DIMS, ExplorationConfig())
    policy.load_tensors(agent.policy_tensors())
    rng = np.random.default_rng(1)
    observation, goal = rng.normal(2, 3, (7, 5)), rng.normal(-1, 0.5, (7, 2))
    with torch.no_grad():
        expected = agent.actor(agent.network_input(observation, goal)).numpy()
    np.testing.assert_array_equal(policy.act(observation, goal, explore=False), expected)
    assert set(policy.expected_tensor_shapes()) == set(agent.policy_tensors())


@pytest.mark.parametrize(
    ("name", "change", "message"),
    [
        ("actor.net.0.weight", lambda a: a[:, :-1], "shape"),
        ("actor.net.2.bias", lambda a: a.astype(np.float64), "dtype"),
        ("goal_normalizer.std", lambda a: a.astype(np.float32), "dtype"),
        ("observation_normalizer.mean", lambda a: np.full_like(a, np.nan), "NaN"),
        ("goal_normalizer.std", lambda a: np.zeros_like(a), "> 0"),
    ],
)
def test_bad_tensor_is_rejected_and_old_weights_kept(name: str, change: object, message: str) -> None:
    policy = ActorPolicy(NETWORK, DIMS, ExplorationConfig())
    good = trained_agent().policy_tensors()
    policy.load_tensors(good)
    rng = np.random.default_rng(2)
    observation, goal = rng.standard_normal((4, 5)), rng.standard_normal((4, 2))
    before = policy.act(observation, goal, explore=False)
    bad = dict(good)
    # a different network's weights everywhere, then one bad tensor
    other = DDPG(DDPGConfig(), NETWORK, DIMS).policy_tensors()
    bad.update({k: v for k, v in other.items() if k.startswith("actor.")})
    bad[name] = change(bad[name])  # type: ignore[operator]
    with pytest.raises(ValueError, match=message) as error:
        policy.load_tensors(bad)
    assert name in str(error.value) or message == "> 0"
    np.testing.assert_array_equal(policy.act(observation, goal, explore=False), before)


def test_missing_or_extra_names_are_rejected() -> None:
    policy = ActorPolicy(NETWORK, DIMS, ExplorationConfig())
    tensors = trained_agent().policy_tensors()
    del tensors["actor.net.0.bias"]
    tensors["critic.net.0.bias"] = np.zeros(3, np.float32)
    with pytest.raises(ValueError, match=r"missing \['actor.net.0.bias'\], unexpected \['critic.net.0.bias'\]"):
        policy.load_tensors(tensors)


def test_exploration_random_and_noise() -> None:
    policy = ActorPolicy(NETWORK, DIMS, ExplorationConfig(random_eps=1.0, noise_eps=0.0))
    rng = np.random.default_rng(3)
    obs, goal = np.zeros((20_000, 5)), np.zeros((20_000, 2))
    actions = policy.act(obs, goal, explore=True, rng=rng)
    assert actions.shape == (20_000, 3) and actions.dtype == np.float32
    assert abs(actions.mean()) < 0.02 and abs(actions.var() - 1 / 3) < 0.01  # U[-1, 1]
    noisy = ActorPolicy(NETWORK, DIMS, ExplorationConfig(random_eps=0.0, noise_eps=0.2))
    greedy = noisy.act(obs[:2000], goal[:2000], explore=False)
    explored = noisy.act(obs[:2000], goal[:2000], explore=True, rng=rng)
    assert np.all(np.abs(explored) <= 1.0)
    assert abs(np.std(explored - greedy) - 0.2) < 0.02
    mixed = ActorPolicy(NETWORK, DIMS, ExplorationConfig(random_eps=0.3, noise_eps=0.0))
    changed = np.any(mixed.act(obs[:5000], goal[:5000], True, rng) != mixed.act(obs[:5000], goal[:5000], False), 1)
    assert abs(changed.mean() - 0.3) < 0.03
    with pytest.raises(ValueError, match="rng"):
        noisy.act(obs[:1], goal[:1], explore=True)
