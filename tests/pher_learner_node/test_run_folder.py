"""One run-folder schema for both trainers: train_local's ``progress.csv`` and the learner node's share their
columns (the stack's are train_local's, in order, then its own), their rows come from one builder, and the
readers that compare.py, config_search.py and the figure scripts use read a run folder of either."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml

from pher_learner_node.config import DDPGConfig, LearnerConfig, NetworkConfig, ReplayConfig, TrainConfig
from pher_learner_node.experiments.aggregate import read_run_csv
from pher_learner_node.experiments.grid import recorded_config
from pher_learner_node.experiments.learner_stats import Statistic, read_series
from pher_learner_node.experiments.milestones import final_statistics
from pher_learner_node.experiments.report import load_runs
from pher_learner_node.learner.core import LearnerCore
from pher_learner_node.learner.loop import LearnerLoop, LoopSettings
from pher_learner_node.params import flatten
from pher_learner_node.run_folder import (
    CHECKPOINT_NAME,
    CONFIG_NAME,
    PROGRESS_NAME,
    STACK_COLUMNS,
    TRAIN_COLUMNS,
    epoch_row,
    finished_epochs,
    flat_config,
    nested,
    read_progress,
)
from pher_learner_node.training.rollout import LockstepEnvs
from pher_learner_node.training.train_local import main as train_local

TINY = [
    "--env", "FetchReach-v4", "--seed", "0", "--epochs", "1", "--cycles", "1", "--episodes-per-cycle", "2",
    "--num-envs", "2", "--updates-per-cycle", "2", "--batch-size", "16", "--network.hidden_size", "8",
    "--network.hidden_layers", "1", "--test-episodes", "2", "--torch-threads", "1",
    "--replay.capacity_transitions", "5000", "--no-progress", "--no-plot",
]  # fmt: skip


def test_the_row_builder_gives_the_columns_in_order() -> None:
    row = epoch_row(epoch=3, env_steps=300, updates=60, episodes=6, test_success=0.5, train_successes=[1.0, 0.0],
                    metrics={"mean_q": -1.5}, beta=0.4, buffer_transitions=300, wall_s=1.23456)  # fmt: skip
    assert tuple(row) == TRAIN_COLUMNS
    assert row["train_success"] == 0.5 and row["mean_q"] == -1.5 and row["wall_s"] == 1.235
    assert math.isnan(row["critic_loss"])
    empty = epoch_row(epoch=1, env_steps=0, updates=0, episodes=0, test_success=math.nan, train_successes=[],
                      metrics={}, beta=0.4, buffer_transitions=0, wall_s=0.0)  # fmt: skip
    assert math.isnan(empty["train_success"])


def test_the_stack_columns_are_train_locals_then_its_own() -> None:
    assert STACK_COLUMNS[: len(TRAIN_COLUMNS)] == TRAIN_COLUMNS
    assert len(set(STACK_COLUMNS)) == len(STACK_COLUMNS)


def test_config_yaml_layout_round_trips() -> None:
    flat = flatten(LearnerConfig())

    assert flat_config(yaml.safe_dump(nested(flat), sort_keys=False)) == flat


def stack_run(folder: Path) -> None:
    """One epoch of the learner node's loop (no ROS), on real FetchReach episodes, writing ``folder``."""
    config = LearnerConfig(
        replay=ReplayConfig(capacity_transitions=5000),
        network=NetworkConfig(hidden_size=8, hidden_layers=1),
        ddpg=DDPGConfig(batch_size=16),
        train=TrainConfig(env_id="FetchReach-v4", epochs=1, cycles_per_epoch=1, episodes_per_cycle=2, num_envs=2,
                          updates_per_cycle=2, test_episodes=2, torch_threads=1),
    )  # fmt: skip
    envs = LockstepEnvs("FetchReach-v4", [0, 1])
    info = envs.info
    rng = np.random.default_rng(0)
    episodes, _ = envs.run(lambda o, g: rng.uniform(-1, 1, (o.shape[0], 4)))
    envs.close()
    core = LearnerCore(config, info.dims, info.max_episode_steps, info.compute_reward, 0)
    loop = LearnerLoop(config, core, lambda _payload: None, folder, LoopSettings(), lambda: 0.0)
    for episode in episodes:
        loop.submit_training(episode)
    while loop.work_once():
        pass
    loop.submit_eval(True)
    loop.submit_eval(False)
    while loop.work_once():
        pass
    assert loop.epoch == 1


def test_a_stack_and_a_train_local_run_folder_read_alike(tmp_path: Path) -> None:
    results = tmp_path / "results"
    local, stack = results / "runs" / "local" / "seed0", results / "runs" / "stack" / "seed0"
    assert train_local([*TINY, "--out", str(local)]) == 0
    stack_run(stack)

    local_columns, local_rows = read_progress(local / PROGRESS_NAME)
    stack_columns, stack_rows = read_progress(stack / PROGRESS_NAME)
    assert tuple(local_columns) == TRAIN_COLUMNS and tuple(stack_columns) == STACK_COLUMNS
    assert len(local_rows) == len(stack_rows) == 1
    for rows in (local_rows, stack_rows):
        assert all(rows[0][name] != "" for name in TRAIN_COLUMNS)  # every shared column is filled
    assert float(stack_rows[0]["test_success"]) == 0.5
    assert (local / CHECKPOINT_NAME).is_file() and (stack / CHECKPOINT_NAME).is_file()
    assert recorded_config((local / CONFIG_NAME).read_text())["train.env_id"] == "FetchReach-v4"

    # the readers of compare.py / config_search.py / the figure scripts
    curves = {curve.mode: curve for curve in load_runs(results)}
    assert sorted(curves) == ["local", "stack"]
    assert [len(curve) for curve in curves.values()] == [1, 1]
    for folder, mode in ((local, "local"), (stack, "stack")):
        curve = read_run_csv(folder / PROGRESS_NAME, mode, 0)
        assert curve.env_steps[0] == curves[mode].env_steps[0] > 0
        assert finished_epochs(folder) == 1
        assert len(read_series(folder / PROGRESS_NAME, mode, 0, Statistic.MEAN_Q).values) == 1
        assert set(final_statistics(folder / PROGRESS_NAME, 1)) == {"mean_q", "mean_abs_td", "critic_loss"}
