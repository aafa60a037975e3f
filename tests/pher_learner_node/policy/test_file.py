"""The one checkpoint → policy loader (``policy.file.policy_from_checkpoint``), behind pher-export, pher-evaluate,
the standalone policy node and scripts/render_policy.py.

Export and render read a checkpoint's config the same way, as recorded: in a checkpoint without
``ddpg.matmul_precision`` and ``ddpg.update_path`` the missing fields take the values such runs had (fp32,
autograd), not today's defaults, so such a checkpoint both renders and exports.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pher_learner_node.checkpoint import load_checkpoint, save_checkpoint
from pher_learner_node.config import RECORDED_BEFORE_FIELD, MatmulPrecision, UpdatePath
from pher_learner_node.policy.export import export_checkpoint
from pher_learner_node.policy.file import load_policy_file, policy_from_checkpoint
from tests.scripts.test_render_policy import RENDER, ROOT, gl_backend


@pytest.fixture(scope="module")
def old_checkpoint(short_checkpoint: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``short_checkpoint`` as a run from before the newer config fields would have written it."""
    payload = load_checkpoint(short_checkpoint)
    payload["config"] = {k: v for k, v in payload["config"].items() if k not in RECORDED_BEFORE_FIELD}
    path = tmp_path_factory.mktemp("old_run") / "checkpoint.pt"
    save_checkpoint(path, payload)
    return path


def test_an_older_checkpoint_loads_as_recorded(old_checkpoint: Path, short_checkpoint: Path) -> None:
    policy, info, config = policy_from_checkpoint(old_checkpoint)
    assert (config.ddpg.matmul_precision, config.ddpg.update_path) == (MatmulPrecision.FP32, UpdatePath.AUTOGRAD)
    current, _, _ = policy_from_checkpoint(short_checkpoint)
    rng = np.random.default_rng(0)
    observation, goal = rng.normal(size=(3, info.observation_size)), rng.normal(size=(3, info.goal_size))
    np.testing.assert_array_equal(policy.act(observation, goal, explore=False),
                                  current.act(observation, goal, explore=False))  # fmt: skip


def test_an_older_checkpoint_is_a_policy_file(old_checkpoint: Path) -> None:
    loaded = load_policy_file(old_checkpoint)
    assert loaded.kind == "checkpoint" and loaded.config is not None
    assert loaded.config.ddpg.matmul_precision == MatmulPrecision.FP32 and loaded.epoch == 1


def test_an_older_checkpoint_exports(old_checkpoint: Path, tmp_path: Path) -> None:
    exported, error = export_checkpoint(old_checkpoint, tmp_path / "policy.onnx")
    assert exported.kind == "onnx" and error < 1e-5


def test_an_older_checkpoint_renders(old_checkpoint: Path, tmp_path: Path) -> None:
    backend, why = gl_backend()
    if backend is None:
        pytest.skip(f"no offscreen GL backend: {why}")
    out = tmp_path / "old.gif"
    result = subprocess.run(
        [sys.executable, str(RENDER), str(old_checkpoint), "--out", str(out), "--episodes", "1", "--max-steps", "2",
         "--width", "64", "--height", "48", "--gl", backend],
        cwd=ROOT, capture_output=True, text=True, timeout=300, env={**os.environ, "MUJOCO_GL": backend},
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-2000:]
    assert out.is_file() and "epoch 1" in result.stdout
