"""The one trained FetchReach-v4 policy of the suite: a session fixture (registered for every test by
tests/conftest.py) shared by the learning check, the ROS evaluation and the robot bridge test, so one session
trains it once, whichever pytest-xdist worker asks first (the others wait on a file lock and read its result)."""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Mapping
from pathlib import Path

import pytest
from filelock import FileLock

from pher_learner_node.config import LearnerConfig, ReplayMode
from pher_learner_node.params import unflatten
from pher_learner_node.training.train_local import LocalTrainer


def reach_config(mode: ReplayMode = ReplayMode.PHER, options: Mapping[str, object] | None = None) -> LearnerConfig:
    """The CI learning config (the quick demo's FetchReach-v4: 3 epochs of 10 cycles x 4 episodes = 2000 env steps,
    3x64, batch 256, 20 updates a cycle, 2 envs, 10 test episodes, seed 1, 1 torch thread), with the flat
    overrides ``options`` (e.g. ``network.layer_norm``); ~20 s of CPU per run on an idle AVX2 EPYC."""
    flat: dict[str, object] = {
        "train.env_id": "FetchReach-v4", "train.seed": 1, "train.epochs": 3, "train.cycles_per_epoch": 10,
        "train.episodes_per_cycle": 4, "train.num_envs": 2, "train.updates_per_cycle": 20,
        "train.test_episodes": 10, "train.torch_threads": 1, "network.hidden_size": 64, "ddpg.batch_size": 256,
    }  # fmt: skip
    config = unflatten(LearnerConfig, {**flat, **(options or {})})
    return dataclasses.replace(config, replay=dataclasses.replace(config.replay, mode=mode))


@dataclasses.dataclass(frozen=True)
class ReachRun:
    """One in-process run: its folder, epochs, test success per epoch, env steps at the end and seconds."""

    out: Path
    epochs: list[int]
    curve: list[float]
    env_steps: int
    seconds: float


def learn_reach(config: LearnerConfig, out: Path) -> ReachRun:
    """Train ``config`` in process into ``out`` (progress.csv, checkpoint.pt)."""
    start = time.perf_counter()
    trainer = LocalTrainer(config, out)
    try:
        rows = trainer.train(show_progress=False)
    finally:
        trainer.close()
    return ReachRun(out, [int(r["epoch"]) for r in rows], [round(float(r["test_success"]), 2) for r in rows],
                    int(rows[-1]["env_steps"]), time.perf_counter() - start)  # fmt: skip


@pytest.fixture(scope="session")
def reach_run(tmp_path_factory: pytest.TempPathFactory) -> ReachRun:
    """One PHER FetchReach-v4 run with :func:`reach_config`, shared by the learning and the evaluation test.

    Trained once per pytest run: the folder and its ``reach_run.json`` live in the run's base temp dir
    (shared by the xdist workers), and the lock makes a second worker wait for the first one's run."""
    shared = tmp_path_factory.getbasetemp()
    if "PYTEST_XDIST_WORKER" in os.environ:
        shared = shared.parent  # the workers' common parent of their own base temp dirs
    out, record = shared / "reach_run", shared / "reach_run.json"
    with FileLock(str(shared / "reach_run.lock")):
        if record.is_file():
            fields = json.loads(record.read_text())
            return ReachRun(**{**fields, "out": Path(fields["out"])})
        run = learn_reach(reach_config(), out)
        record.write_text(json.dumps({**dataclasses.asdict(run), "out": str(run.out)}))
        return run


@pytest.fixture(scope="session")
def reach_checkpoint(reach_run: ReachRun) -> Path:
    """FetchReach-v4 trained to test success >= 0.9 (:func:`reach_run`'s checkpoint)."""
    assert reach_run.curve[-1] >= 0.9, reach_run.curve
    return reach_run.out / "checkpoint.pt"
