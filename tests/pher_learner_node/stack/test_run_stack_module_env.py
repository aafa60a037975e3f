"""run_stack with ``--env-module``: sims, learner and policy of an env that only a module registers learn it (DDS)."""

from __future__ import annotations

import csv
import json
import shutil
import sys
from pathlib import Path

import pytest

from tests.pher_sim_node import goal_envs

pytestmark = pytest.mark.dds
ROOT = Path(__file__).resolve().parents[3]
RUN_STACK = str(ROOT / "scripts" / "run_stack.py")
OVERLAY = """/**:
  ros__parameters:
    train:
      cycles_per_epoch: 10
      episodes_per_cycle: 4
      num_envs: 2
      updates_per_cycle: 20
      test_episodes: 10
    ddpg:
      batch_size: 128
    network:
      hidden_size: 64
      hidden_layers: 2
"""


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_a_module_registered_env_learns_through_the_stack(spawn, tmp_path: Path) -> None:
    """PointReach (no MuJoCo: no joint_states) through real sim, learner and policy processes on localhost."""
    config_dir = tmp_path / "config"
    (config_dir / "env").mkdir(parents=True)
    for name in ("stack.yaml", "policy.yaml"):
        shutil.copy(ROOT / "config" / name, config_dir / name)
    (config_dir / "env" / "PherTestPointReach-v0.yaml").write_text(OVERLAY)
    run_dir = tmp_path / "run"
    stack = spawn([sys.executable, RUN_STACK, "--env", "PherTestPointReach-v0", "--env-module", goal_envs.__name__,
                   "--epochs", "3", "--config-dir", str(config_dir), "--out", str(run_dir), "--no-progress",
                   "--no-plot"], "run_stack")  # fmt: skip
    code = stack.wait(timeout=540)
    assert code == 0, stack.log()[-3000:]
    rows = list(csv.DictReader((run_dir / "progress.csv").read_text().splitlines()))
    curve = [float(row["test_success"]) for row in rows]
    assert len(curve) == 3 and max(curve) >= 0.8, curve
    assert json.loads((run_dir / "summary.json").read_text())["reason"] == "finished"
    sim_log = (run_dir / "logs" / "pher_test_point_reach_0.log").read_text()
    assert "no joint_states topic" in sim_log and f"{goal_envs.__name__}:PherTestPointReach-v0" in sim_log
    assert "reward bounds (-1.0, 0.0)" in (run_dir / "logs" / "learner.log").read_text()  # probed: sparse
