"""Offscreen rendering of deterministic evaluation episodes of a trained actor.

The actor is a policy file (:func:`pher_learner_node.policy.file.load_policy_file`): a train_local or
learner-node checkpoint, read with ``torch.load(weights_only=True)`` through the one checkpoint loader, or an
exported ONNX file. It acts as the policy node's EVAL mode does, ``a = π(clip((o - μ_o)/σ_o), clip((g - μ_g)/σ_g))``.
MuJoCo picks its GL backend from ``MUJOCO_GL`` when it is first imported, so callers set it
(``egl`` or ``osmesa``) before importing this module's env code (``scripts/render_policy.py`` does).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from pher_learner_node.episode import EpisodeDims
from pher_learner_node.policy.file import LoadedPolicy
from pher_learner_node.training.rollout import task_info
from pher_sim_node.envs import make_env

Frame = npt.NDArray[np.uint8]


@dataclass(frozen=True)
class EpisodeRender:
    """Frames of one episode and its final ``is_success``."""

    frames: list[Frame]
    success: bool
    steps: int


def render_episodes(
    policy: LoadedPolicy,
    env_id: str,
    episodes: int,
    seed: int,
    width: int = 480,
    height: int = 360,
    max_steps: int | None = None,
    frame_every: int = 1,
) -> list[EpisodeRender]:
    """Run ``episodes`` deterministic episodes (``π(ô, ĝ)``, no noise), env reset with
    ``seed + i``, rendering every ``frame_every``-th step (and always the first and last)."""
    if episodes < 1 or frame_every < 1:
        raise ValueError(f"episodes and frame_every must be >= 1, got {episodes}, {frame_every}")
    env = make_env(env_id, render_size=(width, height))
    info = task_info(env)
    served = EpisodeDims(policy.info.observation_size, policy.info.goal_size, policy.info.action_size)
    if info.dims != served:
        env.close()
        raise ValueError(f"{env_id} has dims {info.dims}, the policy was built for {served}")
    horizon = info.max_episode_steps if max_steps is None else min(max_steps, info.max_episode_steps)
    results = []
    try:
        for episode in range(episodes):
            observation, _ = env.reset(seed=seed + episode)
            frames = [np.asarray(env.render(), dtype=np.uint8)]
            success = False
            for step in range(horizon):
                rows = (np.asarray(observation[key], dtype=np.float64)[None] for key in ("observation", "desired_goal"))
                action = policy.actor(*rows)[0]
                observation, _, terminated, truncated, step_info = env.step(action)
                success = bool(step_info.get("is_success", 0.0))
                if (step + 1) % frame_every == 0 or step + 1 == horizon:
                    frames.append(np.asarray(env.render(), dtype=np.uint8))
                if terminated or truncated:
                    break
            results.append(EpisodeRender(frames, success, step + 1))
    finally:
        env.close()
    return results


def write_animation(frames: Sequence[Frame], out: str | Path, fps: float) -> Path:
    """GIF (Pillow, through imageio) or MP4 (needs the imageio-ffmpeg package)."""
    import imageio.v2 as imageio

    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    suffix = path.suffix.lower()
    if suffix == ".gif":
        imageio.mimsave(path, list(frames), duration=1000.0 / fps, loop=0)
    elif suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError as error:
            raise RuntimeError("writing .mp4 needs the imageio-ffmpeg package; write a .gif instead") from error
        imageio.mimsave(path, list(frames), fps=fps)
    else:
        raise ValueError(f"output must end in .gif or .mp4, got {path.name!r}")
    return path


def is_blank(frame: Frame, min_std: float = 5.0, min_colours: int = 16) -> bool:
    """True if a frame is (nearly) one colour: pixel std below ``min_std`` or fewer than
    ``min_colours`` distinct RGB values."""
    pixels = np.asarray(frame).reshape(-1, frame.shape[-1])
    return float(pixels.std()) < min_std or len(np.unique(pixels, axis=0)) < min_colours
