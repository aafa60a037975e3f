"""``train.env_processes``: lockstep envs split over worker processes give the same episodes and
states bit for bit, resume across process counts, and report a dead or failing worker clearly."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from pher_learner_node.episode import Episode
from pher_learner_node.training.env_workers import EnvWorker, EnvWorkerError
from pher_learner_node.training.rollout import LocalEnvs, LockstepEnvs
from tests.harness.processes import alive
from tests.harness.waiting import wait_for

SEEDS = [5, 6, 7]


def act(observation: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """A deterministic policy that depends on each env's own state (FetchReach: obs 10, goal 3)."""
    return np.tanh(np.concatenate([goal - observation[:, :3], observation[:, 3:4]], axis=1) * 5.0)


def rounds(envs: LockstepEnvs, count: int) -> list[tuple[list[Episode], np.ndarray]]:
    return [envs.run(act) for _ in range(count)]


def assert_same_rounds(a: list[tuple[list[Episode], np.ndarray]], b: list[tuple[list[Episode], np.ndarray]]) -> None:
    assert len(a) == len(b)
    for (episodes_a, success_a), (episodes_b, success_b) in zip(a, b, strict=True):
        np.testing.assert_array_equal(success_a, success_b)
        for x, y in zip(episodes_a, episodes_b, strict=True):
            for name in ("observation", "achieved_goal", "desired_goal", "action", "reward", "is_success"):
                assert getattr(x, name).tobytes() == getattr(y, name).tobytes(), name


def assert_same_state(a: dict[str, object], b: dict[str, object]) -> None:
    assert a["seeded"] == b["seeded"]
    for x, y in zip(a["envs"], b["envs"], strict=True):  # type: ignore[call-overload]
        assert x["rng"] == y["rng"]
        assert x["mujoco"].tobytes() == y["mujoco"].tobytes()


@pytest.fixture(scope="module")
def reference() -> tuple[list[tuple[list[Episode], np.ndarray]], dict[str, object], dict[str, object]]:
    """Three rounds of three envs in this process, and the state after rounds 1 and 3."""
    envs = LockstepEnvs("FetchReach-v4", SEEDS)
    try:
        first = rounds(envs, 1)
        middle = envs.state()
        rest = rounds(envs, 2)
        return first + rest, middle, envs.state()
    finally:
        envs.close()


@pytest.mark.parametrize("processes", [2, 5])
def test_episodes_and_states_are_the_same_for_any_process_count(reference: tuple, processes: int) -> None:
    """2 processes for 3 envs: an uneven split (2 + 1); 5: one env per process (the count is capped by the
    envs, so 3 processes are the same case)."""
    expected, _, final = reference
    envs = LockstepEnvs("FetchReach-v4", SEEDS, processes=processes)
    try:
        assert len(envs.shares) == min(processes, len(SEEDS)) and len(envs) == 3
        assert_same_rounds(rounds(envs, 3), expected)
        assert_same_state(envs.state(), final)
    finally:
        envs.close()


def test_a_state_resumes_in_another_process_count(reference: tuple) -> None:
    """The state written by one process resumes in two (and is the checkpoint format of before)."""
    expected, middle, final = reference
    envs = LockstepEnvs("FetchReach-v4", SEEDS, processes=2)
    try:
        envs.load_state(middle)
        assert_same_rounds(rounds(envs, 2), expected[1:])
        assert_same_state(envs.state(), final)
    finally:
        envs.close()


def test_a_killed_worker_is_reported_with_its_seeds() -> None:
    envs = LockstepEnvs("FetchReach-v4", [0, 1], processes=2)
    try:
        worker = envs.shares[1]
        assert isinstance(worker, EnvWorker) and worker.pid is not None
        os.kill(worker.pid, signal.SIGKILL)
        with pytest.raises(EnvWorkerError, match=r"seeds \[1\] died \(exit code -9\)"):
            envs.run(act)
    finally:
        envs.close()


def test_a_worker_that_cannot_build_its_envs_says_why() -> None:
    with pytest.raises(EnvWorkerError, match="NoSuchEnv"):
        EnvWorker(LocalEnvs, "NoSuchEnv-v0", [0])


def test_bad_process_counts_are_refused() -> None:
    for bad in (0, -1, 1.5):
        with pytest.raises(ValueError, match="processes must be an int >= 1"):
            LockstepEnvs("FetchReach-v4", [0], processes=bad)  # type: ignore[arg-type]


CHILD = """
import sys
from pher_learner_node.training.rollout import LockstepEnvs
envs = LockstepEnvs("FetchReach-v4", [0, 1], processes=2)
print(envs.shares[1].pid, flush=True)
sys.stdin.read()
"""


def test_workers_do_not_outlive_a_killed_trainer() -> None:
    """SIGKILL of the trainer closes its end of the pipe; the worker exits on its own."""
    trainer = subprocess.Popen([sys.executable, "-c", CHILD], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert trainer.stdout is not None
        worker_pid = int(trainer.stdout.readline())
        os.kill(trainer.pid, signal.SIGKILL)
        trainer.wait(timeout=10)
        wait_for(lambda: not alive(worker_pid), 20.0, f"env worker {worker_pid} exits after its trainer's SIGKILL")
    finally:
        trainer.kill()
