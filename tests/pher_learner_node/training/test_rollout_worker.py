"""The rollout child process of ``train.overlap_updates``: the same episodes as in process, state
round-trips, errors with the child's traceback, no child left behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from pher_learner_node.agent.ddpg import DDPG
from pher_learner_node.config import DDPGConfig, ExplorationConfig, NetworkConfig
from pher_learner_node.training.rollout_worker import RolloutProcess, Rollouts, RolloutSpec, RolloutWorkerError, Round
from tests.harness.processes import alive
from tests.harness.waiting import wait_for

SPEC = RolloutSpec("FetchReach-v4", (11, 12), NetworkConfig(hidden_size=16), ExplorationConfig(), 5.0, (7, 1), 1)


def actor_tensors(rollouts: Rollouts, seed: int) -> dict[str, np.ndarray]:
    torch.manual_seed(seed)
    return DDPG(DDPGConfig(), SPEC.network, rollouts.info.dims).policy_tensors()


def same(a: list[Round], b: list[Round]) -> bool:
    return len(a) == len(b) and all(
        sa == sb and fa == fb and all(np.array_equal(getattr(ea, f), getattr(eb, f)) for ea, eb in zip(xa, xb, strict=True)
                         for f in ("observation", "achieved_goal", "desired_goal", "action", "reward", "is_success"))
        for (xa, sa, fa), (xb, sb, fb) in zip(a, b, strict=True)
    )  # fmt: skip


def test_the_child_collects_the_same_episodes_and_states_round_trip_and_serves_on_after_a_failed_round() -> None:
    local, child = Rollouts(SPEC), RolloutProcess(SPEC)
    try:
        assert child.pid != os.getpid()
        actor = actor_tensors(local, 0)
        for rollouts in (local, child):
            rollouts.start(None, 1, random_actions=True)
        assert same(local.finish(), child.finish())
        for rollouts in (local, child):
            rollouts.start(actor, 2)
            assert rollouts.in_flight
        first_local, first_child = local.finish(), child.finish()
        assert same(first_local, first_child) and len(first_child) == 2 and len(first_child[0][0]) == 2
        saved = child.state()
        child.start(actor, 1)
        after = child.finish()
        child.load_state(saved)  # back to before that round: the same round again
        child.start(actor, 1)
        assert same(child.finish(), after)
        local.start(actor, 1)
        assert same(local.finish(), after)
        with pytest.raises(RuntimeError, match="finish"):
            child.finish()
        # a round that fails in the child raises here with the child's traceback, and the child serves on
        child.start({"actor.nonsense": np.zeros(3)}, 1)
        with pytest.raises(RolloutWorkerError, match="rollout process failed"):
            child.finish()
        child.start(None, 1)  # still serving after an error
        assert len(child.finish()) == 1
    finally:
        local.close()
        child.close()
    assert not child.alive


def test_a_child_that_cannot_build_its_envs_raises_with_its_traceback() -> None:
    """(A child that fails one round is in the test above, on its child process.)"""
    with pytest.raises(RolloutWorkerError, match="FetchNowhere"):
        RolloutProcess(RolloutSpec("FetchNowhere-v4", (0,), NetworkConfig(), ExplorationConfig(), 5.0, (0, 1), 1))


def test_the_child_does_not_outlive_a_killed_trainer(tmp_path: Path) -> None:
    """SIGKILL of the parent closes the pipe: the child sees EOF and exits."""
    script = tmp_path / "parent.py"
    script.write_text(
        "import sys, time\n"
        "from pher_learner_node.config import ExplorationConfig, NetworkConfig\n"
        "from pher_learner_node.training.rollout_worker import RolloutProcess, RolloutSpec\n"
        "if __name__ == '__main__':\n"
        "    child = RolloutProcess(RolloutSpec('FetchReach-v4', (0,), NetworkConfig(hidden_size=8),"
        " ExplorationConfig(), 5.0, (0, 1), 1))\n"
        "    print(child.pid, flush=True)\n"
        "    time.sleep(600)\n"
    )
    root = Path(__file__).resolve().parents[3]
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True, cwd=root,
                              env={**os.environ, "PYTHONPATH": str(root)})  # fmt: skip
    assert parent.stdout is not None
    child_pid = int(parent.stdout.readline())
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait(timeout=10)
    try:
        wait_for(lambda: not alive(child_pid), 20.0, "the rollout child exits after its parent's SIGKILL")
    finally:
        if alive(child_pid):
            os.kill(child_pid, signal.SIGKILL)
