"""Config validation: clear errors naming the field; derived quantities."""

from __future__ import annotations

import pytest

from pher_learner_node.config import (
    ConfigError,
    DDPGConfig,
    ExplorationConfig,
    NetworkConfig,
    ReplayConfig,
    ReplayMode,
    TrainConfig,
)  # fmt: skip


@pytest.mark.parametrize(
    ("build", "field"),
    [
        (lambda: ReplayConfig(alpha=-0.1), "replay.alpha"),
        (lambda: ReplayConfig(capacity_transitions=1e6), "replay.capacity_transitions"),  # type: ignore[arg-type]
        (lambda: ReplayConfig(beta0=1.5), "replay.beta0"),
        (lambda: ReplayConfig(priority_epsilon=0.0), "replay.priority_epsilon"),
        (lambda: ReplayConfig(mode="pher"), "replay.mode"),  # type: ignore[arg-type]
        (lambda: NetworkConfig(hidden_size=0), "network.hidden_size"),
        (lambda: NetworkConfig(layer_norm=1), "network.layer_norm"),  # type: ignore[arg-type]
        (lambda: DDPGConfig(gamma=1.0), "ddpg.gamma"),
        (lambda: DDPGConfig(batch_size=True), "ddpg.batch_size"),  # type: ignore[arg-type]
        (lambda: DDPGConfig(actor_lr=float("nan")), "ddpg.actor_lr"),
        (lambda: ExplorationConfig(random_eps=1.2), "exploration.random_eps"),
        (lambda: TrainConfig(num_envs=3, episodes_per_cycle=4), "train.episodes_per_cycle"),
        (lambda: TrainConfig(env_id=""), "train.env_id"),
        (lambda: TrainConfig(overlap_updates=1), "train.overlap_updates"),  # type: ignore[arg-type]
        (lambda: TrainConfig(env_processes=0), "train.env_processes"),
        # train.epochs 0 is refused, so run_stack never starts every node to train nothing
        (lambda: TrainConfig(epochs=0), "train.epochs"),
        (lambda: TrainConfig(env_processes=True), "train.env_processes"),  # type: ignore[arg-type]
    ],
)
def test_invalid_values_name_the_field(build: object, field: str) -> None:
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        build()  # type: ignore[operator]


def test_derived_values() -> None:
    replay = ReplayConfig(replay_k=4, beta0=0.4, beta_annealing_updates=100)
    assert replay.future_p == pytest.approx(0.8)
    assert replay.beta(0) == pytest.approx(0.4) and replay.beta(50) == pytest.approx(0.7)
    assert replay.beta(1000) == 1.0
    assert DDPGConfig(gamma=0.98).target_range == pytest.approx((-50.0, 0.0))
    assert ReplayMode.PHER.relabels and ReplayMode.PHER.prioritized
    assert not ReplayMode.PER.relabels and not ReplayMode.UNIFORM.prioritized


def test_the_pher_papers_beta_schedule_from_the_command_line() -> None:
    """β0 = 0 annealed to 1 (the PHER paper) is ``--replay.beta0 0``: an int 0 becomes the float 0.0,
    β(0) = 0 (unweighted first update), linear to 1 at beta_annealing_updates, 1 afterwards."""
    import argparse

    from pher_learner_node.config import LearnerConfig
    from pher_learner_node.params import add_arguments, overrides_from_args, unflatten

    parser = argparse.ArgumentParser()
    add_arguments(parser, LearnerConfig)
    args = parser.parse_args(["--replay.beta0", "0", "--replay.beta_annealing_updates", "100"])
    replay = unflatten(LearnerConfig, overrides_from_args(args, LearnerConfig)).replay
    assert replay.beta0 == 0.0 and isinstance(replay.beta0, float)
    assert [replay.beta(u) for u in (0, 25, 50, 100, 10_000)] == pytest.approx([0.0, 0.25, 0.5, 1.0, 1.0])


def test_the_test_episode_seeds_are_the_committed_runs_ones() -> None:
    """One formula for train_local's test envs and the stack's eval sims; changing it would change every run's
    test episodes (and so the comparability of the committed results)."""
    from pher_learner_node.config import TEST_SEED_OFFSET, seed_of_test_episode

    assert TEST_SEED_OFFSET == 1_000_003
    assert [seed_of_test_episode(2, i) for i in range(3)] == [1_002_003, 1_002_004, 1_002_005]
