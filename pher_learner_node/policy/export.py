"""``pher-export CHECKPOINT --out policy.onnx``: a trained actor as an ONNX file plus its JSON sidecar.

The exported graph is the deterministic policy of the policy node's EVAL mode, normalizer and clip
folded in::

    ô = clip((observation - μ_o) / σ_o, -c, c)      in float64, then cast to float32
    ĝ = clip((desired_goal - μ_g) / σ_g, -c, c)     in float64, then cast to float32
    action = tanh(W_L relu(… relu(W_1 [ô, ĝ] + b_1)) + b_L)        float32, [B, action] in [-1, 1]

(each ``relu(z)`` is ``relu(LN(z))`` for a ``network.layer_norm`` actor: ONNX LayerNormalization)

with a dynamic batch dimension. After writing, the file is run by onnxruntime on a batch of inputs
and compared with the numpy policy (:class:`~pher_learner_node.policy.core.NumpyActor`); an export
that differs by more than ``VERIFY_ATOL`` is refused. Both files are written atomically. The
sidecar (:class:`~pher_learner_node.policy.file.PolicyInfo`) records the env id and its module
(``train.env_module``, so ``scripts/evaluate.py`` needs no ``--env-module``), contract version, sizes, action
bounds, clip, network (``layer_norm`` included) and the training run (checkpoint SHA-256, mode, seed, epoch).
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import tempfile
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from pher_learner_node.agent.networks import Actor
from pher_learner_node.agent.policy import ActorPolicy
from pher_learner_node.policy.file import (
    INPUT_NAMES,
    OUTPUT_NAME,
    LoadedPolicy,
    PolicyFileError,
    PolicyInfo,
    load_policy_file,
    policy_from_checkpoint,
    sha256_of,
    sidecar_path,
)
from pher_msgs_py.exit_codes import ExitCode

VERIFY_ATOL = 1e-5
"""Largest |onnxruntime - numpy| accepted when verifying an export (float32 rounding of a 3-layer MLP)."""
OPSET = 18


class ExportedPolicy(nn.Module):
    """The graph that is exported (see the module docstring)."""

    observation_mean: torch.Tensor
    observation_std: torch.Tensor
    goal_mean: torch.Tensor
    goal_std: torch.Tensor

    def __init__(self, policy: ActorPolicy) -> None:
        super().__init__()
        stats = policy.statistics
        for name in ("observation_normalizer", "goal_normalizer"):
            prefix = name.split("_")[0]
            self.register_buffer(f"{prefix}_mean", torch.from_numpy(stats[f"{name}.mean"].astype(np.float64)))
            self.register_buffer(f"{prefix}_std", torch.from_numpy(stats[f"{name}.std"].astype(np.float64)))
        self.clip = float(policy.observation_clip)
        self.actor = Actor(policy.dims, _network_of(policy))
        self.actor.load_state_dict(policy.actor.state_dict())
        self.actor.requires_grad_(False)
        self.actor.eval()

    def forward(self, observation: torch.Tensor, desired_goal: torch.Tensor) -> torch.Tensor:
        o = torch.clamp((observation - self.observation_mean) / self.observation_std, -self.clip, self.clip)
        g = torch.clamp((desired_goal - self.goal_mean) / self.goal_std, -self.clip, self.clip)
        action: torch.Tensor = self.actor(torch.cat([o, g], dim=-1).to(torch.float32))
        return action


def _network_of(policy: ActorPolicy) -> Any:
    from pher_learner_node.config import NetworkConfig

    linear = [m for m in policy.actor.net if isinstance(m, nn.Linear)]
    layer_norm = any(isinstance(m, nn.LayerNorm) for m in policy.actor.net)
    return NetworkConfig(hidden_size=linear[0].out_features, hidden_layers=len(linear) - 1, layer_norm=layer_norm)


def export_onnx(policy: ActorPolicy, out: Path) -> None:
    """Write the ONNX graph of ``policy`` to ``out`` atomically (torch's dynamo exporter, dynamic batch)."""
    model = ExportedPolicy(policy).eval()
    example = (torch.zeros(2, policy.dims.observation, dtype=torch.float64),
               torch.zeros(2, policy.dims.goal, dtype=torch.float64))  # fmt: skip
    batch = torch.export.Dim("batch", min=1)
    out.parent.mkdir(parents=True, exist_ok=True)
    descriptor, temporary_name = tempfile.mkstemp(prefix=f".{out.name}.", dir=out.parent)
    os.close(descriptor)
    temporary = Path(temporary_name)
    logging.getLogger("torch.onnx").setLevel(logging.ERROR)  # "torchvision is not installed" notices
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            program = torch.onnx.export(
                model, example, input_names=list(INPUT_NAMES), output_names=[OUTPUT_NAME], opset_version=OPSET,
                dynamic_shapes={"observation": {0: batch}, "desired_goal": {0: batch}}, dynamo=True,
                verbose=False, report=False,
            )  # fmt: skip
        assert program is not None
        program.save(str(temporary), external_data=False)
        os.replace(temporary, out)
    finally:
        if temporary.exists():
            temporary.unlink()


def verify(exported: LoadedPolicy, policy: ActorPolicy, rows: int = 64, seed: int = 0) -> float:
    """Max |onnxruntime - numpy| over ``rows`` random inputs around the normalizer's mean."""
    from pher_learner_node.policy.numpy_actor import NumpyActor

    rng = np.random.default_rng(seed)
    stats = policy.statistics
    observation = stats["observation_normalizer.mean"] + 2.0 * stats[
        "observation_normalizer.std"
    ] * rng.standard_normal((rows, policy.dims.observation))
    goal = stats["goal_normalizer.mean"] + 2.0 * stats["goal_normalizer.std"] * rng.standard_normal(
        (rows, policy.dims.goal)
    )
    return float(np.max(np.abs(exported.actor(observation, goal) - NumpyActor.from_policy(policy)(observation, goal))))


def export_checkpoint(checkpoint: Path, out: Path) -> tuple[LoadedPolicy, float]:
    """Checkpoint → ``out`` (.onnx) + ``out.json``, verified; returns the loaded export and its max error."""
    if out.suffix != ".onnx":
        raise PolicyFileError(f"--out {out} must end in .onnx")
    policy, info, _config = policy_from_checkpoint(checkpoint)
    export_onnx(policy, out)
    info = PolicyInfo(**{**info.__dict__, "onnx_sha256": sha256_of(out)})
    info.write_sidecar(sidecar_path(out))
    exported = load_policy_file(out)
    error = verify(exported, policy)
    if not error <= VERIFY_ATOL:
        raise PolicyFileError(f"{out}: onnxruntime differs from the numpy policy by {error:.3g} > {VERIFY_ATOL}")
    return exported, error


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pher-export", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    parser.add_argument("checkpoint", type=Path, help="checkpoint.pt of a train_local or run_stack run folder")
    parser.add_argument("--out", type=Path, required=True, help="the ONNX file to write (its sidecar: .json beside it)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from pher_learner_node.front_door import FrontDoorError, check_input_file, check_output_file

    try:
        check_input_file(args.checkpoint, "checkpoint")
        check_output_file(args.out, "--out")
        exported, error = export_checkpoint(args.checkpoint, args.out)
    except (FrontDoorError, PolicyFileError) as problem:
        print(f"pher-export: error: {problem}", file=sys.stderr)
        return ExitCode.CONFIG_ERROR
    except ImportError as missing:
        print(f"pher-export: error: {missing.name} is not installed: pip install 'pher-stack[export]'", file=sys.stderr)
        return ExitCode.CONFIG_ERROR
    info = exported.info
    print(f"pher-export: wrote {args.out} and {sidecar_path(args.out)} ({info.env_ref}, obs {info.observation_size} "
          f"+ goal {info.goal_size} → action {info.action_size}; onnxruntime vs numpy max error {error:.2g})")  # fmt: skip
    return ExitCode.OK


if __name__ == "__main__":
    sys.exit(main())
