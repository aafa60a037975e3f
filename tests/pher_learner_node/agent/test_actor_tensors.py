"""The torch-free actor manifest is the torch actor's own, and its validation names each problem."""

from __future__ import annotations

import numpy as np
import pytest

from pher_learner_node.agent.actor_tensors import actor_tensor_manifest, validate_actor_tensors
from pher_learner_node.agent.ddpg import DDPG
from pher_learner_node.agent.networks import Actor
from pher_learner_node.config import DDPGConfig, NetworkConfig
from pher_learner_node.episode import EpisodeDims

DIMS = EpisodeDims(observation=5, goal=2, action=3)


@pytest.mark.parametrize("layer_norm", [False, True])
@pytest.mark.parametrize(("hidden_size", "hidden_layers"), [(16, 1), (16, 2), (256, 3), (8, 4)])
def test_the_manifest_is_the_torch_actors_state_dict(hidden_size: int, hidden_layers: int, layer_norm: bool) -> None:
    network = NetworkConfig(hidden_size=hidden_size, hidden_layers=hidden_layers, layer_norm=layer_norm)
    manifest = actor_tensor_manifest(network, DIMS)
    actor = {
        f"actor.{name}": (tuple(value.shape), np.dtype(np.float32))
        for name, value in Actor(DIMS, network).state_dict().items()
    }
    assert {name: spec for name, spec in manifest.items() if name.startswith("actor.")} == actor
    assert list(manifest)[: len(actor)] == list(actor)  # input to output, as the state dict orders them
    # and what the learner publishes fits it exactly
    tensors = DDPG(DDPGConfig(), network, DIMS).policy_tensors()
    validate_actor_tensors(manifest, tensors)
    assert {name: (array.shape, array.dtype) for name, array in tensors.items()} == manifest


def valid() -> dict[str, np.ndarray]:
    manifest = actor_tensor_manifest(NetworkConfig(hidden_size=4, hidden_layers=1), DIMS)
    return {name: np.ones(shape, dtype=dtype) for name, (shape, dtype) in manifest.items()}


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda t: t.pop("actor.net.2.bias"), r"missing \['actor.net.2.bias'\]"),
        (lambda t: t.update(extra=np.ones(1)), r"unexpected \['extra'\]"),
        (lambda t: t.update({"actor.net.0.weight": np.ones((4, 6), np.float32)}), r"shape \(4, 6\), expected \(4, 7\)"),
        (lambda t: t.update({"actor.net.0.bias": np.ones(4, np.float64)}), "dtype float64, expected float32"),
        (lambda t: t.update({"goal_normalizer.mean": np.array([0.0, np.nan])}), "NaN or inf"),
        (lambda t: t.update({"observation_normalizer.std": np.zeros(5)}), "must be > 0"),
        (lambda t: t.update({"actor.net.2.weight": [[1.0] * 4] * 3}), "is a list, expected numpy.ndarray"),
    ],
)  # fmt: skip
def test_validation_names_the_tensor_and_the_problem(change, message: str) -> None:
    manifest = actor_tensor_manifest(NetworkConfig(hidden_size=4, hidden_layers=1), DIMS)
    tensors = valid()
    validate_actor_tensors(manifest, tensors)
    change(tensors)
    with pytest.raises(ValueError, match=message):
        validate_actor_tensors(manifest, tensors)
