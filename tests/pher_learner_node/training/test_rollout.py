"""``rollout.LocalEnvs``: the in-process share of the lockstep envs; ``LockstepEnvs`` when an env fails."""

from __future__ import annotations

import numpy as np
import pytest

from pher_learner_node.training.rollout import LocalEnvs, LockstepEnvs
from tests.pher_sim_node.faults import Fault, FaultyEnv


def test_start_and_finish_return_what_reset_and_step_return() -> None:
    """``start_*`` + ``finish`` is the EnvWorker interface over the same reset and step."""
    direct, split = LocalEnvs("FetchReach-v4", [3, 4]), LocalEnvs("FetchReach-v4", [3, 4])
    try:
        split.start_reset()
        for a, b in zip(direct.reset(), split.finish(), strict=True):
            assert a.shape[0] == 2 and a.dtype == np.float64
            assert a.tobytes() == b.tobytes()
        action = np.array([[0.5, -0.5, 0.2, 1.0], [-0.3, 0.1, 0.0, -1.0]])
        split.start_step(action)
        for a, b in zip(direct.step(action), split.finish(), strict=True):
            assert a.tobytes() == b.tobytes()
    finally:
        direct.close()
        split.close()


def test_finish_without_a_start_raises_a_clear_error() -> None:
    """``finish()`` without a ``start_*()`` raises a RuntimeError, which (unlike an ``assert``) holds under ``-O``."""
    envs = LocalEnvs("FetchReach-v4", [0])
    try:
        with pytest.raises(RuntimeError, match="without a start_reset"):
            envs.finish()
        envs.start_reset()
        envs.finish()
        with pytest.raises(RuntimeError, match="without a start_reset"):
            envs.finish()  # a result is returned once
    finally:
        envs.close()


def _toward_goal(observation: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """A row-wise policy: each env's action depends on its own row only (so a frozen row changes no other)."""
    return np.concatenate([np.clip(10 * (goal - observation[:, :3]), -1, 1), np.zeros((len(goal), 1))], axis=1)


@pytest.mark.parametrize("processes", [1, 2])
@pytest.mark.parametrize("fault", list(Fault))
def test_a_failed_env_leaves_out_its_episode_and_the_others_are_unchanged(fault: Fault, processes: int) -> None:
    """An env exception or a NaN observation ends neither the in-process trainer nor the replay buffer: the
    failed env sits out the rest of its episode, which is left out and named; every other episode, and the
    failed env's next one, equal those of a run without the fault, bit for bit."""
    seeds = [3, 4, 5, 6]
    reference, faulty = LockstepEnvs("FetchReach-v4", seeds, processes), LockstepEnvs("FetchReach-v4", seeds, processes)
    try:
        faulty.local.envs[1] = FaultyEnv(faulty.local.envs[1], 7, fault)  # seed 4, in this process's share
        for round_ in range(2):
            expected, expected_success = reference.run(_toward_goal)
            episodes, success = faulty.run(_toward_goal)
            kept = [0, 2, 3] if round_ == 0 else [0, 1, 2, 3]
            assert len(episodes) == len(kept)
            for episode, index in zip(episodes, kept, strict=True):
                for name in ("observation", "achieved_goal", "desired_goal", "action", "reward", "is_success"):
                    assert getattr(episode, name).tobytes() == getattr(expected[index], name).tobytes(), (round_, name)
            if round_ == 0:
                assert [seed for seed, _ in faulty.last_failures] == [4]
                cause = "InjectedFaultError" if fault in (Fault.RAISE_BEFORE, Fault.RAISE_AFTER) else "non-finite"
                assert cause in faulty.last_failures[0][1], faulty.last_failures
                # the success of the kept episodes only: the failed env does not count as a failure, 0, in
                # train_local's train and test success, just as the stack counts only episodes it stored
                assert np.array_equal(success, expected_success[kept])
            else:
                assert faulty.last_failures == [] and np.array_equal(success, expected_success)
    finally:
        reference.close()
        faulty.close()


def test_a_round_whose_every_env_failed_has_no_episode_and_no_success() -> None:
    """Every env failed: no episode and no success value (train_local then leaves the round out of its train
    success and reports a test success of NaN, as for an epoch without test episodes)."""
    envs = LockstepEnvs("FetchReach-v4", [3])
    try:
        envs.local.envs[0] = FaultyEnv(envs.local.envs[0], 2, Fault.RAISE_AFTER)
        episodes, success = envs.run(_toward_goal)
        assert episodes == [] and success.shape == (0,) and [seed for seed, _ in envs.last_failures] == [3]
    finally:
        envs.close()
