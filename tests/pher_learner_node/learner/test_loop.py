"""LearnerLoop without ROS: update ratio, weights schedule, epochs, evaluation rounds, CSV, checkpoint."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from pher_learner_node.config import ConfigError, DDPGConfig, LearnerConfig, NetworkConfig, ReplayConfig, TrainConfig
from pher_learner_node.learner.core import LearnerCore
from pher_learner_node.learner.loop import (
    LearnerLoop,
    LoopSettings,
    episodes_per_epoch,
    epoch_end_episodes,
    updates_due,
)
from pher_learner_node.run_folder import STACK_COLUMNS, TRAIN_COLUMNS
from pher_learner_node.training.rollout import LockstepEnvs
from pher_msgs_py import WeightsPayload


def config(**train: int) -> LearnerConfig:
    values = {"env_id": "FetchReach-v4", "epochs": 2, "cycles_per_epoch": 2, "episodes_per_cycle": 2,
              "num_envs": 2, "updates_per_cycle": 3, "test_episodes": 2, "torch_threads": 1, **train}  # fmt: skip
    return LearnerConfig(
        replay=ReplayConfig(capacity_transitions=10_000),
        network=NetworkConfig(hidden_size=16, hidden_layers=2),
        ddpg=DDPGConfig(batch_size=32),
        train=TrainConfig(**values),
    )


@pytest.mark.parametrize(
    ("warmup", "updates_per_cycle", "episodes_per_cycle", "stored", "due"),
    [
        (0, 20, 4, 0, 0), (0, 20, 4, 1, 5), (0, 20, 4, 4, 20), (0, 3, 2, 1, 1), (0, 3, 2, 3, 4),
        (2, 3, 2, 1, 0), (2, 3, 2, 2, 0), (2, 3, 2, 4, 3), (0, 0, 2, 10, 0), (0, 1, 4, 3, 0), (0, 1, 4, 4, 1),
    ],
)  # fmt: skip
def test_updates_due_table(warmup: int, updates_per_cycle: int, episodes_per_cycle: int, stored: int, due: int) -> None:
    cfg = LearnerConfig(train=TrainConfig(warmup_episodes=warmup, updates_per_cycle=updates_per_cycle,
                                          episodes_per_cycle=episodes_per_cycle, num_envs=1))  # fmt: skip
    assert updates_due(cfg, stored) == due


def test_epoch_size_matches_the_in_process_trainer() -> None:
    cfg = LearnerConfig(train=TrainConfig(cycles_per_epoch=25, episodes_per_cycle=4, num_envs=4, warmup_episodes=8))
    assert episodes_per_epoch(cfg) == 100
    assert [epoch_end_episodes(cfg, k) for k in (1, 2, 3)] == [108, 208, 308]
    assert updates_due(cfg, epoch_end_episodes(cfg, 1)) == 25 * 20  # one epoch = 25 cycles of 20 updates


def test_loop_settings_are_validated() -> None:
    with pytest.raises(ConfigError, match="weights_interval"):
        LoopSettings(weights_interval=-1)
    with pytest.raises(ConfigError, match="eval_round_timeout_s"):
        LoopSettings(eval_round_timeout_s=0.0)


class FakeClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture(scope="module")
def episodes() -> list:
    envs = LockstepEnvs("FetchReach-v4", [0, 1])
    rng = np.random.default_rng(0)
    out = []
    for _ in range(5):
        batch, _ = envs.run(lambda o, g: rng.uniform(-1, 1, (o.shape[0], 4)))
        out += batch
    envs.close()
    return out


def make_loop(cfg: LearnerConfig, out_dir: Path | None, clock: FakeClock | None = None, **settings: float):
    envs = LockstepEnvs(cfg.train.env_id, [0])
    info = envs.info
    core = LearnerCore(cfg, info.dims, info.max_episode_steps, info.compute_reward, cfg.train.seed)
    published: list[WeightsPayload] = []
    loop = LearnerLoop(cfg, core, published.append, out_dir, LoopSettings(**settings), clock or FakeClock())
    return loop, published


def drain(loop: LearnerLoop) -> None:
    while loop.work_once():
        pass


def test_ratio_weights_epochs_and_evaluation(episodes: list, tmp_path: Path) -> None:
    cfg = config()
    loop, published = make_loop(cfg, tmp_path)
    for episode in episodes[:3]:
        loop.submit_training(episode)
    drain(loop)
    assert loop.core.updates == updates_due(cfg, 3) == 4
    assert [p.version for p in published] == [1]  # every 3 updates (= updates_per_cycle)
    assert published[0].metadata["eval_round"] == 0 and published[0].metadata["episodes_consumed"] == 2
    loop.submit_training(episodes[3])
    drain(loop)
    # epoch 1 ends at 4 episodes and 6 updates: the snapshot goes out with an evaluation request
    assert loop.boundaries == 1 and loop.epoch == 0 and loop.core.updates == 6
    request = published[-1]
    assert request.metadata["eval_round"] > 0 and request.metadata["eval_episodes"] == 2
    snapshot = loop.core.policy_tensors()
    assert all(np.array_equal(request.tensors[k], snapshot[k]) for k in snapshot)
    loop.submit_eval(True)
    drain(loop)
    assert loop.epoch == 0
    loop.submit_eval(False)
    drain(loop)
    assert loop.epoch == 1 and loop.test_success == 0.5
    rows = list(csv.DictReader(Path(tmp_path / "progress.csv").read_text().splitlines()))
    assert [int(r["epoch"]) for r in rows] == [1]
    assert float(rows[0]["test_success"]) == 0.5 and int(rows[0]["env_steps"]) == 200
    assert int(rows[0]["updates"]) == 6 and int(rows[0]["episodes"]) == 4
    assert list(rows[0])[: len(TRAIN_COLUMNS)] == list(TRAIN_COLUMNS)
    assert tuple(rows[0]) == STACK_COLUMNS
    assert (tmp_path / "checkpoint.pt").is_file()
    # eval results outside a round are ignored
    loop.submit_eval(True)
    drain(loop)
    assert loop.test_episodes == 2


def test_training_stops_after_the_last_epoch(episodes: list) -> None:
    cfg = config(epochs=1, test_episodes=1)
    loop, _published = make_loop(cfg, None)
    for episode in episodes[:7]:
        loop.submit_training(episode)
    drain(loop)
    assert loop.training_done and loop.episodes_stored == 4 and loop.episodes_ignored == 3
    assert loop.core.updates == 6 and not loop.finished
    loop.submit_eval(True)
    drain(loop)
    assert loop.finished and loop.test_success == 1.0
    stats = loop.stats({"incomplete": 2})
    assert stats.epoch == 1 and stats.dropped_incomplete == 2 and stats.episodes_stored == 4
    assert stats.transitions_stored == 200 and stats.env_steps == 200


def test_a_stalled_round_is_requested_again(episodes: list) -> None:
    clock = FakeClock()
    cfg = config(epochs=1, test_episodes=3)
    loop, published = make_loop(cfg, None, clock, eval_round_timeout_s=10.0)
    for episode in episodes[:4]:
        loop.submit_training(episode)
    drain(loop)
    loop.submit_eval(True)
    drain(loop)
    first_request = published[-1].metadata["eval_round"]
    assert first_request > 0
    clock.now = 11.0
    drain(loop)
    assert published[-1].metadata["eval_round"] > first_request and published[-1].metadata["eval_episodes"] == 2
    loop.submit_eval(True)
    loop.submit_eval(False)
    drain(loop)
    assert loop.finished and loop.test_success == pytest.approx(2 / 3)


def test_no_test_episodes_gives_nan_success(episodes: list) -> None:
    loop, _ = make_loop(config(epochs=1, test_episodes=0), None)
    for episode in episodes[:4]:
        loop.submit_training(episode)
    drain(loop)
    assert loop.finished and math.isnan(loop.test_success)


def test_checkpoint_resume_continues_counters_rows_and_the_core(episodes: list, tmp_path: Path) -> None:
    cfg = config(epochs=3, test_episodes=1)
    loop, first = make_loop(cfg, tmp_path)
    for episode in episodes[:5]:
        loop.submit_training(episode)
    drain(loop)
    loop.submit_eval(True)
    drain(loop)
    loop.save_checkpoint()
    from pher_learner_node.checkpoint import load_checkpoint

    resumed, published = make_loop(cfg, tmp_path)
    resumed.load_state_dict(load_checkpoint(tmp_path / "checkpoint.pt"))
    assert (resumed.epoch, resumed.episodes_stored, resumed.core.updates) == (1, 5, 7)
    assert resumed.rows == loop.rows
    assert published and published[-1].metadata["eval_round"] == 0  # the resumed actor goes out at once
    # a policy must load it: it orders after everything its predecessor published (its version comes from
    # the checkpoint, and a predecessor that published past its last checkpoint had higher ones)
    assert published[-1].order > max(payload.order for payload in first)
    for name, tensor in loop.core.policy_tensors().items():
        assert np.array_equal(published[-1].tensors[name], tensor)
    # both continue identically from here (same replay, priorities and RNG states)
    for each in (loop, resumed):
        each.submit_training(episodes[5])
        drain(each)
    assert loop.core.updates == resumed.core.updates == updates_due(cfg, 6) == 9
    loop.submit_training(episodes[6])
    resumed.submit_training(episodes[6])
    drain(loop)
    drain(resumed)
    for name, tensor in loop.core.policy_tensors().items():
        assert np.array_equal(resumed.core.policy_tensors()[name], tensor), name


def test_stats_never_see_an_episode_half_stored(episodes: list) -> None:
    """Storing an episode and the stats snapshot share a lock, so the stats timer never reads
    ``transitions_stored`` after an episode went into the replay but ``episodes_stored`` before it was counted
    (e.g. 1,000 transitions with 19 episodes of 50 steps). A reader thread races the store with a tiny GIL
    switch interval, and every snapshot must be consistent."""
    import sys
    import threading

    cfg = config(epochs=1000, updates_per_cycle=0)  # no updates: only the stores race the reader
    loop, _published = make_loop(cfg, None)
    steps = episodes[0].steps
    assert all(episode.steps == steps for episode in episodes)
    torn: list[tuple[int, int]] = []
    done = threading.Event()

    def read() -> None:
        while not done.is_set():
            stats = loop.stats({})
            if stats.transitions_stored != steps * stats.episodes_stored or stats.env_steps != stats.transitions_stored:
                torn.append((stats.episodes_stored, stats.transitions_stored))

    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    reader = threading.Thread(target=read)
    reader.start()
    try:
        for index in range(150):
            loop.submit_training(episodes[index % len(episodes)])
            drain(loop)
    finally:
        done.set()
        reader.join()
        sys.setswitchinterval(interval)
    assert loop.episodes_stored == 150
    assert torn == [], f"{len(torn)} torn snapshots, e.g. {torn[:3]}"
