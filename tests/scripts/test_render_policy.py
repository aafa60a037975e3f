"""scripts/render_policy.py: the actor is rebuilt from a real train_local checkpoint (weights_only
load) and an untrained policy's episodes are rendered offscreen to a GIF whose frames are not blank.

The render test needs an offscreen GL backend (egl: libegl1 + libgl1, or osmesa: libosmesa6);
each is probed in a child process, since MuJoCo binds its backend at import, and the test is
skipped, naming both failures, only when neither works."""

from __future__ import annotations

import functools
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pher_learner_node.config import LearnerConfig
from pher_learner_node.params import unflatten

ROOT = Path(__file__).resolve().parents[2]
RENDER = ROOT / "scripts" / "render_policy.py"
PROBE = """
import gymnasium as gym, gymnasium_robotics
gym.register_envs(gymnasium_robotics)
env = gym.make("FetchReach-v4", render_mode="rgb_array", width=32, height=24)
env.reset(seed=0)
frame = env.render()
assert frame is not None and frame.shape == (24, 32, 3), frame
print("ok")
"""


@functools.cache
def gl_backend() -> tuple[str | None, str]:
    """The first offscreen backend that renders a frame, or (None, why each failed)."""
    failures = []
    for backend in ("egl", "osmesa"):
        env = {**os.environ, "MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend}
        try:
            probe = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True,
                                   timeout=120)  # fmt: skip
        except subprocess.TimeoutExpired:
            failures.append(f"{backend}: timed out")
            continue
        if probe.returncode == 0 and "ok" in probe.stdout:
            return backend, ""
        last = (probe.stderr.strip().splitlines() or ["no output"])[-1]
        failures.append(f"{backend}: {last}")
    return None, "; ".join(failures)


@pytest.fixture(scope="module")
def untrained_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A checkpoint written by the real trainer before any epoch (untrained actor, fresh stats)."""
    from pher_learner_node.training.train_local import LocalTrainer

    out = tmp_path_factory.mktemp("untrained")
    config = unflatten(LearnerConfig, {"train.env_id": "FetchReach-v4", "train.num_envs": 1,
                                       "train.episodes_per_cycle": 1, "train.test_episodes": 1,
                                       "train.torch_threads": 1, "network.hidden_size": 32,
                                       "replay.capacity_transitions": 1000, "train.seed": 3})  # fmt: skip
    trainer = LocalTrainer(config, out)
    try:
        trainer.save()
    finally:
        trainer.close()
    return out / "checkpoint.pt"


def test_load_policy_acts_like_the_trainers_actor(untrained_checkpoint: Path) -> None:
    from pher_learner_node.policy.file import load_policy_file
    from pher_learner_node.training.train_local import LocalTrainer

    loaded = load_policy_file(untrained_checkpoint)
    assert loaded.config is not None
    assert loaded.config.train.env_id == "FetchReach-v4" and loaded.config.network.hidden_size == 32
    assert loaded.epoch == 0
    reference = LocalTrainer(loaded.config, untrained_checkpoint.parent / "again")  # same seed → same init
    try:
        reference.policy.load_tensors(reference.core.policy_tensors())
        rng = np.random.default_rng(0)
        observation, goal = rng.normal(size=(5, 10)), rng.normal(size=(5, 3))
        want = reference.policy.act(observation, goal, explore=False)
    finally:
        reference.close()
    np.testing.assert_allclose(loaded.actor(observation, goal), want, rtol=0, atol=2e-6)  # numpy vs torch float32


def test_load_policy_rejects_a_corrupted_checkpoint(tmp_path: Path) -> None:
    from pher_learner_node.policy.file import PolicyFileError, load_policy_file

    bad = tmp_path / "checkpoint.pt"
    bad.write_bytes(b"not a torch file")
    with pytest.raises(PolicyFileError, match="corrupted"):
        load_policy_file(bad)
    result = subprocess.run([sys.executable, str(RENDER), str(bad), "--out", str(tmp_path / "x.gif")],
                            cwd=ROOT, capture_output=True, text=True, timeout=120)  # fmt: skip
    assert result.returncode == 2 and "corrupted" in result.stderr


def test_is_blank() -> None:
    from pher_learner_node.experiments.render import is_blank

    assert is_blank(np.full((24, 32, 3), 127, np.uint8))
    assert not is_blank(np.random.default_rng(0).integers(0, 256, (24, 32, 3), dtype=np.uint8))


def test_render_untrained_policy_to_gif(untrained_checkpoint: Path, tmp_path: Path) -> None:
    backend, why = gl_backend()
    if backend is None:
        pytest.skip(f"no offscreen GL backend works here ({why}); install libegl1+libgl1 or libosmesa6")
    import imageio.v2 as imageio

    from pher_learner_node.experiments.render import is_blank

    out = tmp_path / "untrained.gif"
    result = subprocess.run([sys.executable, str(RENDER), str(untrained_checkpoint), "--env", "FetchReach-v4",
                             "--episodes", "2", "--max-steps", "4", "--width", "96", "--height", "72",
                             "--gl", backend, "--out", str(out)],
                            cwd=ROOT, capture_output=True, text=True, timeout=180)  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "episode 0 (env seed 12345): success=" in result.stdout
    assert "episode 1 (env seed 12346): success=" in result.stdout
    assert "wrote 10 frames" in result.stdout  # 2 episodes x (reset frame + 4 steps)
    frames = imageio.mimread(out)
    assert len(frames) == 10
    for frame in frames:
        assert frame.shape[:2] == (72, 96)
        assert not is_blank(np.asarray(frame)[..., :3])
