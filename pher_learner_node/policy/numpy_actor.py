"""The actor in float32 numpy, from tensors named as in :mod:`pher_learner_node.agent.actor_tensors`.

    x̂ = clip(([o, g] - [μ_o, μ_g]) / [σ_o, σ_g], -c, c)        in float64, then cast to float32
    π(x̂) = tanh(W_L relu(... relu(W_0 x̂ + b_0)) + b_L)          in float32

and with LayerNorm tensors (``network.layer_norm``) each ``relu(z)`` is ``relu(γ (z - mean z) /
sqrt(var z + ε) + β)``, mean and variance over the layer's units, in float32.

No torch: the policy node (training or standalone) acts with this alone. It equals
``ActorPolicy.act(explore=False)`` to float32 rounding (tested).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from pher_learner_node.agent.actor_tensors import LAYER_NORM_EPS, actor_layer_names, actor_norm_names, has_layer_norm

if TYPE_CHECKING:
    from pher_learner_node.agent.policy import ActorPolicy

FloatArray = npt.NDArray[np.float64]


class NumpyActor:
    """``π`` of the module docstring; ``tensors`` must already be validated (the callers do)."""

    def __init__(self, tensors: Mapping[str, npt.NDArray[Any]], observation_clip: float) -> None:
        layer_norm = has_layer_norm(tensors)
        weights = sum(1 for name in tensors if name.startswith("actor.net.") and name.endswith(".weight"))
        hidden_layers = (weights - 1) // 2 if layer_norm else weights - 1
        names = actor_layer_names(hidden_layers, layer_norm)
        self.weights: list[npt.NDArray[np.float32]] = [
            np.asarray(tensors[f"{name}.weight"], dtype=np.float32).T.copy() for name in names
        ]
        self.biases: list[npt.NDArray[np.float32]] = [
            np.asarray(tensors[f"{name}.bias"], dtype=np.float32).copy() for name in names
        ]
        self.observation_mean = np.array(tensors["observation_normalizer.mean"], dtype=np.float64)
        self.observation_std = np.array(tensors["observation_normalizer.std"], dtype=np.float64)
        self.goal_mean = np.array(tensors["goal_normalizer.mean"], dtype=np.float64)
        self.goal_std = np.array(tensors["goal_normalizer.std"], dtype=np.float64)
        self.clip = observation_clip
        self._mean = np.concatenate((self.observation_mean, self.goal_mean))
        self._std = np.concatenate((self.observation_std, self.goal_std))
        self._layers = list(zip(self.weights, self.biases, strict=True))
        self.norms: list[tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]] | None = (
            [
                (
                    np.asarray(tensors[f"{name}.weight"], np.float32).copy(),
                    np.asarray(tensors[f"{name}.bias"], np.float32).copy(),
                )
                for name in actor_norm_names(hidden_layers)
            ]
            if layer_norm
            else None
        )
        """(γ, β) of every hidden layer's LayerNorm, or None without."""

    @classmethod
    def from_policy(cls, policy: ActorPolicy) -> NumpyActor:
        """The numpy copy of a torch :class:`~pher_learner_node.agent.policy.ActorPolicy`."""
        return cls(policy.tensors(), policy.observation_clip)

    def __call__(self, observation: FloatArray, goal: FloatArray) -> npt.NDArray[np.float32]:
        # Elementwise the same float64 then float32 operations as clip((x - mean) / std) per part, concatenated,
        # with in-place ufuncs: a one-row forward is dominated by numpy's per-call cost, not by the FLOPs.
        inputs = np.concatenate((observation, goal), axis=1)
        np.subtract(inputs, self._mean, out=inputs)
        np.divide(inputs, self._std, out=inputs)
        np.maximum(inputs, -self.clip, out=inputs)
        np.minimum(inputs, self.clip, out=inputs)
        hidden: npt.NDArray[np.float32] = inputs.astype(np.float32)
        *layers, (last_weight, last_bias) = self._layers
        for index, (weight, bias) in enumerate(layers):
            hidden = hidden @ weight
            np.add(hidden, bias, out=hidden)
            if self.norms is not None:
                hidden = _layer_norm(hidden, *self.norms[index])
            np.maximum(hidden, 0.0, out=hidden)
        hidden = hidden @ last_weight
        np.add(hidden, last_bias, out=hidden)
        np.tanh(hidden, out=hidden)
        return hidden


def _layer_norm(
    hidden: npt.NDArray[np.float32], weight: npt.NDArray[np.float32], bias: npt.NDArray[np.float32]
) -> npt.NDArray[np.float32]:
    """``γ (z - mean z) / sqrt(var z + ε) + β`` per row, in float32."""
    centred = hidden - hidden.mean(axis=-1, keepdims=True)
    scale = np.float32(1.0) / np.sqrt(np.square(centred).mean(axis=-1, keepdims=True) + np.float32(LAYER_NORM_EPS))
    result: npt.NDArray[np.float32] = centred * scale * weight + bias
    return result
