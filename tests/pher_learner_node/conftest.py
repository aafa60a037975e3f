"""A barely trained FetchReach-v4 checkpoint for the policy-file, export and standalone-node tests (real training);
the trained one (``reach_run``, ``reach_checkpoint``) is in tests/trained_reach.py, for the whole suite."""

from __future__ import annotations

from pathlib import Path

import pytest

from pher_learner_node.training.train_local import main as train_local_main
from tests.trained_reach import ReachRun, learn_reach, reach_config

__all__ = ["ReachRun", "learn_reach", "reach_config"]  # the learning checks import them from here too

SMALL = ["--env", "FetchReach-v4", "--num-envs", "2", "--test-episodes", "2", "--network.hidden_size", "64",
         "--torch-threads", "1", "--no-progress", "--no-plot", "--seed", "1"]  # fmt: skip


@pytest.fixture(scope="session")
def short_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One short epoch (400 env steps, 3x64): a real, barely trained actor and normalizer (~5 s)."""
    out = tmp_path_factory.mktemp("short_run")
    assert train_local_main([*SMALL, "--epochs", "1", "--cycles", "2", "--episodes-per-cycle", "4",
                             "--updates-per-cycle", "10", "--out", str(out)]) == 0  # fmt: skip
    return out / "checkpoint.pt"
