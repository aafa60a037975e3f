"""The actor's tensors by name, without torch: what a weights payload, a checkpoint's policy and the
numpy actor hold, and the one validation every loader applies.

An actor of ``L = hidden_layers`` ReLU layers of ``H = hidden_size`` units over ``x = [ô, ĝ]`` has the
keys of ``Actor(dims, network).state_dict()`` (:mod:`pher_learner_node.agent.networks`), prefixed
``actor.``; linear layer ``k`` of the MLP is module ``net.{s k}``, with ``s = 2`` (a ReLU sits between two
layers) or, with ``network.layer_norm``, ``s = 3`` (a LayerNorm ``net.{3k+1}`` and a ReLU)::

    actor.net.{s k}.weight    [w_{k+1}, w_k]  float32     w_0 = obs + goal, w_1..w_L = H, w_{L+1} = action
    actor.net.{s k}.bias      [w_{k+1}]       float32     k = 0..L
    actor.net.{3k+1}.weight   [H]             float32     LayerNorm γ, k = 0..L-1 (layer_norm only)
    actor.net.{3k+1}.bias     [H]             float32     LayerNorm β
    observation_normalizer.mean, .std   [obs]   float64  (std > 0)
    goal_normalizer.mean, .std          [goal]  float64  (std > 0)

The policy node validates and acts on these with numpy alone, so it never imports torch
(tested against the torch actor's own state dict).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

from pher_learner_node.config import NetworkConfig
from pher_learner_node.episode import EpisodeDims

TensorManifest = dict[str, tuple[tuple[int, ...], np.dtype[np.generic]]]
"""Name → (shape, dtype) of every tensor a loader requires."""

STATISTICS = (
    "observation_normalizer.mean",
    "observation_normalizer.std",
    "goal_normalizer.mean",
    "goal_normalizer.std",
)
POSITIVE = ("observation_normalizer.std", "goal_normalizer.std")


LAYER_NORM_EPS = 1e-5
"""ε of the hidden layers' LayerNorm, ``(z - mean) / sqrt(var + ε)`` (torch's nn.LayerNorm default)."""


def actor_layer_names(hidden_layers: int, layer_norm: bool = False) -> list[str]:
    """``actor.net.{s k}`` for every linear layer ``k = 0..hidden_layers``, input to output
    (``s = 3`` with layer_norm, else 2)."""
    stride = 3 if layer_norm else 2
    return [f"actor.net.{stride * k}" for k in range(hidden_layers + 1)]


def actor_norm_names(hidden_layers: int) -> list[str]:
    """``actor.net.{3k+1}``: the LayerNorm of every hidden layer ``k = 0..hidden_layers-1`` (layer_norm only)."""
    return [f"actor.net.{3 * k + 1}" for k in range(hidden_layers)]


def has_layer_norm(tensors: Mapping[str, object]) -> bool:
    """True where the actor tensors hold LayerNorm parameters (module 1 has parameters only then)."""
    return "actor.net.1.weight" in tensors


def actor_tensor_manifest(network: NetworkConfig, dims: EpisodeDims) -> TensorManifest:
    """The names, shapes and dtypes of the module docstring for ``network`` over ``dims``."""
    widths = [dims.observation + dims.goal, *[network.hidden_size] * network.hidden_layers, dims.action]
    manifest: TensorManifest = {}
    norms = actor_norm_names(network.hidden_layers) if network.layer_norm else []
    for k, name in enumerate(actor_layer_names(network.hidden_layers, network.layer_norm)):
        manifest[f"{name}.weight"] = ((widths[k + 1], widths[k]), np.dtype(np.float32))
        manifest[f"{name}.bias"] = ((widths[k + 1],), np.dtype(np.float32))
        if k < len(norms):  # the state dict's order: a layer's norm right after it
            manifest[f"{norms[k]}.weight"] = ((network.hidden_size,), np.dtype(np.float32))
            manifest[f"{norms[k]}.bias"] = ((network.hidden_size,), np.dtype(np.float32))
    for name in STATISTICS:
        size = dims.observation if name.startswith("observation") else dims.goal
        manifest[name] = ((size,), np.dtype(np.float64))
    return manifest


def validate_actor_tensors(manifest: TensorManifest, tensors: Mapping[str, npt.NDArray[np.generic]]) -> None:
    """Raise ValueError naming the first tensor that is missing, unexpected, not an array, of the wrong
    shape or dtype, not finite, or (a normalizer std) not > 0. Nothing is loaded here."""
    missing = sorted(set(manifest) - set(tensors))
    extra = sorted(set(tensors) - set(manifest))
    if missing or extra:
        raise ValueError(f"policy tensors mismatch: missing {missing}, unexpected {extra}")
    for name, (shape, dtype) in manifest.items():
        array = tensors[name]
        if not isinstance(array, np.ndarray):
            raise ValueError(f"tensor {name!r} is a {type(array).__name__}, expected numpy.ndarray")
        if array.shape != shape:
            raise ValueError(f"tensor {name!r} has shape {array.shape}, expected {shape}")
        if array.dtype != dtype:
            raise ValueError(f"tensor {name!r} has dtype {array.dtype}, expected {dtype}")
        if not np.all(np.isfinite(array)):
            raise ValueError(f"tensor {name!r} contains NaN or inf")
    for name in POSITIVE:
        if np.any(np.asarray(tensors[name], dtype=np.float64) <= 0.0):
            raise ValueError(f"tensor {name!r} must be > 0 everywhere")
