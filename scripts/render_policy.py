#!/usr/bin/env python3
"""Render deterministic evaluation episodes of a trained policy offscreen to a GIF (or MP4).

    MUJOCO_GL=egl python scripts/render_policy.py runs/compare/FetchPush-v4/pher/seed0/checkpoint.pt \\
        --env FetchPush-v4 --episodes 3 --out docs/results/FetchPush-v4/pher.gif

The actor is read from a train_local checkpoint with ``torch.load(weights_only=True)``. Prints each
episode's final is_success and the success rate. ``--gl`` (default: $MUJOCO_GL, else egl) picks
MuJoCo's offscreen backend: egl (libegl1 + libgl1) or osmesa (libosmesa6). MP4 needs the
imageio-ffmpeg package; GIF works with what is installed.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pher_msgs_py.exit_codes import ExitCode


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoint", type=Path, help="train_local checkpoint.pt")
    parser.add_argument("--env", help="env id (default: the checkpoint's train.env_id)")
    parser.add_argument("--episodes", type=int, default=3, help="episodes to render (default 3)")
    parser.add_argument("--seed", type=int, default=12345, help="env seed of the first episode (+1 per episode)")
    parser.add_argument("--out", type=Path, default=Path("policy.gif"), help="output .gif or .mp4")
    parser.add_argument("--width", type=int, default=480)
    parser.add_argument("--height", type=int, default=360)
    parser.add_argument("--fps", type=float, default=25.0)
    parser.add_argument("--frame-every", type=int, default=1, help="keep every k-th step's frame")
    parser.add_argument("--max-steps", type=int, help="cut episodes after this many steps")
    parser.add_argument("--gl", choices=("egl", "osmesa", "glfw"), help="MuJoCo GL backend (default $MUJOCO_GL or egl)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    backend = args.gl or os.environ.get("MUJOCO_GL") or "egl"
    os.environ["MUJOCO_GL"] = backend
    if backend in ("egl", "osmesa"):
        os.environ.setdefault("PYOPENGL_PLATFORM", backend)
    from pher_learner_node.policy.file import PolicyFileError, load_policy_file

    try:
        loaded = load_policy_file(args.checkpoint)
        if loaded.config is None:
            raise PolicyFileError(f"{args.checkpoint}: not a training checkpoint (an ONNX file? use pher-evaluate)")
    except PolicyFileError as error:
        print(f"render_policy.py: {error}", file=sys.stderr)
        return ExitCode.CONFIG_ERROR
    from pher_learner_node.experiments.render import render_episodes, write_animation  # MuJoCo: a good file only

    env_id = args.env or loaded.config.train.env_ref
    if env_id != loaded.config.train.env_ref:
        print(f"note: checkpoint was trained on {loaded.config.train.env_id}, rendering {env_id}", file=sys.stderr)
    print(f"{args.checkpoint}: {loaded.config.replay.mode.value} seed {loaded.config.train.seed}, "
          f"epoch {loaded.epoch}; GL backend {backend}")  # fmt: skip
    episodes = render_episodes(loaded, env_id, args.episodes, args.seed, args.width, args.height,
                               args.max_steps, args.frame_every)  # fmt: skip
    frames = []
    for index, episode in enumerate(episodes):
        print(f"episode {index} (env seed {args.seed + index}): success={int(episode.success)} "
              f"steps={episode.steps}")  # fmt: skip
        frames.extend(episode.frames)
    rate = sum(e.success for e in episodes) / len(episodes)
    out = write_animation(frames, args.out, args.fps)
    print(f"success rate {rate:.2f} over {len(episodes)} episodes; wrote {len(frames)} frames to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
