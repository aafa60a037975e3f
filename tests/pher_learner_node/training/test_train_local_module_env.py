"""train_local learns an env that only a module registers (``--env-module``), its env workers importing it too."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from tests.pher_sim_node import goal_envs

REPOSITORY = Path(__file__).resolve().parents[3]


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_train_local_learns_a_module_registered_env(tmp_path: Path) -> None:
    """PointReach (pure numpy, 15 steps) through the CLI with 2 env processes reaches test success 0.8."""
    out = tmp_path / "run"
    result = subprocess.run(
        [sys.executable, "-m", "pher_learner_node.training.train_local", "--out", str(out),
         "--env", "PherTestPointReach-v0", "--env-module", goal_envs.__name__, "--epochs", "4", "--cycles", "10",
         "--train.episodes_per_cycle", "2", "--train.num_envs", "2", "--updates-per-cycle", "20",
         "--train.test_episodes", "20", "--network.hidden_size", "64", "--network.hidden_layers", "2",
         "--batch-size", "128", "--train.env_processes", "2", "--no-progress", "--no-plot"],
        cwd=REPOSITORY, capture_output=True, text=True, timeout=540,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-2000:]
    with (out / "progress.csv").open() as stream:
        curve = [float(row["test_success"]) for row in csv.DictReader(stream)]
    assert len(curve) == 4 and max(curve) >= 0.8, f"PointReach did not learn: {curve}"
    recorded = yaml.safe_load((out / "config.yaml").read_text())
    assert recorded["train"]["env_id"] == "PherTestPointReach-v0"
    assert recorded["train"]["env_module"] == goal_envs.__name__
