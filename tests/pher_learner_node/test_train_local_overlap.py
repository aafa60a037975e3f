"""``train.overlap_updates``: what each cycle's updates see, and on which thread they run."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import pytest

from pher_learner_node.config import LearnerConfig
from pher_learner_node.params import unflatten
from pher_learner_node.train_local import LocalTrainer

SMALL = {
    "train.env_id": "FetchReach-v4", "train.cycles_per_epoch": 3, "train.episodes_per_cycle": 2,
    "train.num_envs": 2, "train.updates_per_cycle": 2, "train.test_episodes": 0, "ddpg.batch_size": 16,
    "network.hidden_size": 8, "replay.capacity_transitions": 5000,
}  # fmt: skip


def spied_cycles(overlap: bool, warmup_episodes: int, tmp_path: Path) -> list[tuple[str, int]]:
    """(thread name, transitions stored when the updates began) for each cycle of one epoch."""
    config = unflatten(LearnerConfig, {**SMALL, "train.overlap_updates": overlap,
                                       "train.warmup_episodes": warmup_episodes})  # fmt: skip
    trainer = LocalTrainer(config, tmp_path)
    seen: list[tuple[str, int]] = []
    update = trainer.core.update

    def spy(updates: int) -> Any:
        seen.append((threading.current_thread().name, trainer.core.transitions_stored))
        return update(updates)

    trainer.core.update = spy  # type: ignore[method-assign]
    try:
        trainer.run_epoch()
    finally:
        trainer.close()
    return seen


@pytest.mark.parametrize("warmup_episodes", [0, 2])
def test_each_cycle_s_updates_see_the_replay_before_its_episodes(tmp_path: Path, warmup_episodes: int) -> None:
    steps = 2 * 50  # a cycle stores 2 FetchReach episodes of 50 steps
    warm = warmup_episodes * 50
    overlapped = spied_cycles(True, warmup_episodes, tmp_path / "overlap")
    sequential = spied_cycles(False, warmup_episodes, tmp_path / "sequential")
    assert [stored for _, stored in sequential] == [warm + steps, warm + 2 * steps, warm + 3 * steps]
    assert all(name == threading.main_thread().name for name, _ in sequential)
    if warmup_episodes == 0:  # the first cycle has nothing to update on: collect, then update
        assert overlapped[0] == (threading.main_thread().name, steps)
        assert [stored for _, stored in overlapped[1:]] == [steps, 2 * steps]
        assert all(name.startswith("pher_updates") for name, _ in overlapped[1:])
    else:
        assert [stored for _, stored in overlapped] == [warm, warm + steps, warm + 2 * steps]
        assert all(name.startswith("pher_updates") for name, _ in overlapped)
