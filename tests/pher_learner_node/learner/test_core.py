"""LearnerCore on real FetchReach episodes: counters, target schedule, state round trip."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from pher_learner_node.agent.policy import ActorPolicy
from pher_learner_node.checkpoint import load_checkpoint, save_checkpoint
from pher_learner_node.config import DDPGConfig, LearnerConfig, NetworkConfig, ReplayConfig, ReplayMode
from pher_learner_node.learner.core import LearnerCore
from tests.pher_learner_node.helpers import fetch_reach_episodes


@pytest.fixture(scope="module")
def reach() -> tuple[list, object]:
    episodes, compute_reward, envs = fetch_reach_episodes(4, seed=3)
    envs.close()
    return episodes, compute_reward


def small_config(mode: ReplayMode) -> LearnerConfig:
    return LearnerConfig(
        replay=ReplayConfig(mode=mode, capacity_transitions=10_000),
        network=NetworkConfig(hidden_size=32, hidden_layers=2),
        ddpg=DDPGConfig(batch_size=64, target_update_interval=5),
    )


def make_core(reach: tuple[list, object], mode: ReplayMode, seed: int = 0) -> LearnerCore:
    episodes, compute_reward = reach
    return LearnerCore(small_config(mode), episodes[0].dims, 50, compute_reward, seed)  # type: ignore[arg-type]


def test_counters_normalizer_and_metrics(reach: tuple[list, object]) -> None:
    core = make_core(reach, ReplayMode.PHER)
    with pytest.raises(ValueError, match="no episode"):
        core.update(1)
    for episode in reach[0]:
        core.add_episode(episode)
    assert core.counters() == {"updates": 0, "episodes": 4, "transitions_added": 200, "transitions_stored": 200}
    observations = np.concatenate([e.observation[:-1] for e in reach[0]])
    np.testing.assert_allclose(core.agent.observation_normalizer.mean, observations.mean(0), rtol=1e-10)
    metrics = core.update(12)
    assert set(metrics) == {"critic_loss", "actor_loss", "mean_q", "mean_abs_td", "beta"}
    assert core.updates == 12 and all(np.isfinite(v) for v in metrics.values())
    assert core.update(0) == {}


def test_target_networks_follow_the_schedule(reach: tuple[list, object]) -> None:
    core = make_core(reach, ReplayMode.UNIFORM)
    for episode in reach[0]:
        core.add_episode(episode)
    initial = [p.clone() for p in core.agent.critic_target.parameters()]
    core.update(4)
    assert all(torch.equal(a, b) for a, b in zip(initial, core.agent.critic_target.parameters(), strict=True))
    core.update(1)  # 5th update: polyak step
    assert not all(torch.equal(a, b) for a, b in zip(initial, core.agent.critic_target.parameters(), strict=True))


@pytest.mark.parametrize("mode", list(ReplayMode))
def test_state_round_trip_continues_bit_for_bit(reach: tuple[list, object], mode: ReplayMode, tmp_path: Path) -> None:
    a = make_core(reach, mode, seed=1)
    for episode in reach[0][:3]:
        a.add_episode(episode)
    a.update(7)
    save_checkpoint(tmp_path / "core.pt", a.state_dict())
    a.add_episode(reach[0][3])
    metrics_a = a.update(6)
    b = make_core(reach, mode, seed=999)
    b.load_state_dict(load_checkpoint(tmp_path / "core.pt"))
    b.add_episode(reach[0][3])
    metrics_b = b.update(6)
    assert metrics_a == metrics_b
    for x, y in zip(a.agent.actor.parameters(), b.agent.actor.parameters(), strict=True):
        assert torch.equal(x, y)
    assert a.counters() == b.counters()
    if a.replay.real is not None and b.replay.real is not None:
        assert a.replay.real.tree._tree.tobytes() == b.replay.real.tree._tree.tobytes()


def test_policy_tensors_load_into_actor_policy(reach: tuple[list, object]) -> None:
    core = make_core(reach, ReplayMode.PHER_WEIGHTED)
    for episode in reach[0]:
        core.add_episode(episode)
    core.update(3)
    config = core.config
    policy = ActorPolicy(config.network, core.dims, config.exploration, config.ddpg.observation_clip)
    policy.load_tensors(core.policy_tensors())
    episode = reach[0][0]
    with torch.no_grad():
        expected = core.agent.actor(core.agent.network_input(episode.observation[:5], episode.desired_goal[:5]))
    np.testing.assert_array_equal(
        policy.act(episode.observation[:5], episode.desired_goal[:5], False), expected.numpy()
    )
