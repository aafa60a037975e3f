"""``ddpg.matmul_precision``: the bf16/bf32 update against the fp32 reference, the setting's mirroring
(config ↔ flat params ↔ CLI ↔ ROS parameters), and records that predate the field."""

from __future__ import annotations

import argparse
from enum import Enum

import numpy as np
import pytest
import torch

from pher_learner_node.agent.ddpg import DDPG
from pher_learner_node.agent.native_bf16 import bf16_supported, native_bf16
from pher_learner_node.agent.precision import emulation_warning, update_precision
from pher_learner_node.config import (
    DDPGConfig,
    LearnerConfig,
    MatmulPrecision,
    NetworkConfig,
    UpdatePath,
    fastest_matmul_precision,
)
from pher_learner_node.episode import EpisodeDims
from pher_learner_node.params import add_arguments, flatten, overrides_from_args, unflatten, unflatten_recorded
from pher_learner_node.replay.her import TransitionBatch
from tests.pher_learner_node.helpers import random_batch

DIMS = EpisodeDims(observation=25, goal=3, action=4)  # FetchPush's sizes
BATCH = 1024


def fixed_batch() -> TransitionBatch:
    return random_batch(DIMS)


def one_update(precision: MatmulPrecision) -> tuple[dict[str, float], np.ndarray, torch.Tensor, DDPG]:
    """The defaults' 3x256 networks, Q' moved to -5 so the TD targets are not all clipped to 0."""
    torch.manual_seed(0)
    agent = DDPG(DDPGConfig(matmul_precision=precision), NetworkConfig(), DIMS)
    with torch.no_grad():
        for critic in (agent.critic, agent.critic_target):
            critic.net[-1].bias.fill_(-5.0)  # type: ignore[union-attr]
    parameters = [*agent.critic.parameters(), *agent.actor.parameters()]
    before = torch.cat([p.detach().flatten().clone() for p in parameters])
    metrics, td = agent.update(fixed_batch())
    step = torch.cat([p.detach().flatten() for p in parameters]) - before
    return metrics, td, step, agent


@pytest.mark.parametrize(
    "precision",
    [
        pytest.param(
            MatmulPrecision.BF32,
            marks=pytest.mark.skipif(not bf16_supported(), reason="bf32 is plain fp32 without native bf16"),
        ),
        MatmulPrecision.BF16,
    ],
)
def test_fast_update_matches_the_fp32_reference_on_a_fixed_batch(precision: MatmulPrecision) -> None:
    """Tolerances (measured 3-4e-4 relative TD error, 1e-5 on the losses, step cosine 0.995):
    ‖δ - δ_fp32‖ / ‖δ_fp32‖ ≤ 5e-3, |δ - δ_fp32| ≤ 1e-2, each loss within 1e-3 relative, and the
    parameter step of one critic + actor Adam update at cosine ≥ 0.98 to the fp32 step."""
    reference_metrics, reference_td, reference_step, _ = one_update(MatmulPrecision.FP32)
    metrics, td, step, agent = one_update(precision)
    assert not np.array_equal(td, reference_td), "the setting changed nothing: the GEMMs ran in fp32"
    assert np.linalg.norm(td - reference_td) / np.linalg.norm(reference_td) <= 5e-3
    assert np.abs(td - reference_td).max() <= 1e-2
    for name, value in reference_metrics.items():
        assert metrics[name] == pytest.approx(value, rel=1e-3), name
    cosine = torch.nn.functional.cosine_similarity(step, reference_step, dim=0)
    assert float(cosine) >= 0.98
    # master weights, their gradients and the Adam moments stay float32
    for network in (agent.actor, agent.critic, agent.actor_target, agent.critic_target):
        assert {p.dtype for p in network.parameters()} == {torch.float32}
    assert {p.grad.dtype for p in agent.critic.parameters() if p.grad is not None} == {torch.float32}
    moments = [v for state in agent.critic_optimizer.state.values() for v in state.values() if v.dim() > 0]
    assert moments and {m.dtype for m in moments} == {torch.float32}


def test_fp32_is_deterministic_and_unchanged_by_the_output_layer() -> None:
    """FP32 runs no autocast: two fp32 updates from the same seed agree bit for bit."""
    _, td_a, step_a, _ = one_update(MatmulPrecision.FP32)
    _, td_b, step_b, _ = one_update(MatmulPrecision.FP32)
    assert np.array_equal(td_a, td_b) and torch.equal(step_a, step_b)


def test_bf16_runs_hidden_layers_in_bf16_and_output_layers_in_fp32() -> None:
    torch.manual_seed(0)
    agent = DDPG(DDPGConfig(matmul_precision=MatmulPrecision.BF16), NetworkConfig(hidden_size=8), DIMS)
    seen: dict[str, torch.dtype] = {}
    for index, layer in enumerate(agent.critic.net):
        if isinstance(layer, torch.nn.Linear):
            layer.register_forward_hook(lambda _m, _i, out, index=index: seen.__setitem__(f"{index}", out.dtype))
    inputs = torch.zeros(4, DIMS.observation + DIMS.goal)
    with update_precision(MatmulPrecision.BF16):
        q = agent.critic(inputs, torch.zeros(4, DIMS.action))
    last = str(len(agent.critic.net) - 1)
    assert seen.pop(last) == torch.float32 and q.dtype == torch.float32
    assert set(seen.values()) == {torch.bfloat16}


def test_bf32_switch_is_restored_after_the_update_even_on_error() -> None:
    matmul = torch.backends.mkldnn.matmul
    before = matmul.fp32_precision
    with update_precision(MatmulPrecision.BF32):
        assert matmul.fp32_precision == "bf16"
    assert matmul.fp32_precision == before
    with pytest.raises(RuntimeError, match="boom"), update_precision(MatmulPrecision.BF32):
        raise RuntimeError("boom")
    assert matmul.fp32_precision == before


def test_the_default_precision_is_this_cpus_fastest() -> None:
    """The default precision is bf16 only where bf16 is native (the CPU flags, not torch's bf16 support:
    tests/.../test_native_bf16.py) and fp32 elsewhere. On a CPU without native bf16 (an AVX2-only AMD EPYC)
    oneDNN cannot build the fused update's bf16 primitive ("could not create a primitive descriptor for the
    inner product forward propagation primitive") and emulated bf16 is slower than fp32."""
    expected = MatmulPrecision.BF16 if native_bf16() else MatmulPrecision.FP32
    assert fastest_matmul_precision() is expected
    assert DDPGConfig().matmul_precision is expected and LearnerConfig().ddpg.matmul_precision is expected
    assert flatten(LearnerConfig())["ddpg.matmul_precision"] == expected.value


def test_a_recorded_precision_is_kept_whatever_this_cpus_default() -> None:
    """A run's config.yaml names its precision, so a resume elsewhere keeps the arithmetic it ran with."""
    for precision in MatmulPrecision:
        recorded = {"ddpg.matmul_precision": precision.value}
        assert unflatten_recorded(LearnerConfig, recorded).ddpg.matmul_precision is precision


def test_the_fused_bf16_update_runs_on_any_cpu() -> None:
    """On a CPU without native bf16 the fused bf16 path falls back to addmm's emulation, since oneDNN's
    linear cannot build a bf16 primitive there."""
    torch.manual_seed(0)
    agent = DDPG(DDPGConfig(matmul_precision=MatmulPrecision.BF16, update_path=UpdatePath.FUSED),
                 NetworkConfig(hidden_size=32), DIMS)  # fmt: skip
    metrics, td = agent.update(random_batch(DIMS, size=64))
    assert td.shape == (64,) and np.isfinite(td).all()
    assert all(np.isfinite(value) for value in metrics.values())


def test_a_bf16_setting_without_native_bf16_is_warned_about_with_the_fix() -> None:
    """bf16 (or bf32) on a CPU without native bf16 is slower than fp32, so setting it draws a warning with the fix."""
    for precision in MatmulPrecision:
        assert emulation_warning(precision, native_bf16=True) is None
    assert emulation_warning(MatmulPrecision.FP32, native_bf16=False) is None
    for precision in (MatmulPrecision.BF16, MatmulPrecision.BF32):
        message = emulation_warning(precision, native_bf16=False)
        assert message is not None and f"matmul_precision {precision.value}" in message
        assert "--ddpg.matmul_precision fp32" in message and "ddpg.matmul_precision:=fp32" in message


def test_the_agent_warns_only_where_bf16_is_emulated() -> None:
    import warnings

    from pher_learner_node.agent.ddpg import DDPG
    from pher_learner_node.episode import EpisodeDims

    for precision in MatmulPrecision:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            DDPG(DDPGConfig(matmul_precision=precision), NetworkConfig(), EpisodeDims(10, 3, 4))
        emulated = [w for w in caught if issubclass(w.category, RuntimeWarning) and "no native bf16" in str(w.message)]
        assert len(emulated) == (0 if native_bf16() or precision is MatmulPrecision.FP32 else 1), precision


SETTINGS = [("ddpg.matmul_precision", p) for p in MatmulPrecision] + [("ddpg.update_path", u) for u in UpdatePath]


@pytest.mark.parametrize(("field", "value"), SETTINGS, ids=lambda v: getattr(v, "value", v))
def test_update_settings_round_trip_through_flat_params_and_the_cli(field: str, value: Enum) -> None:
    """``ddpg.matmul_precision`` and ``ddpg.update_path``: config ↔ flat params ↔ CLI."""
    config = unflatten(LearnerConfig, {field: value.value})
    assert getattr(config.ddpg, field.split(".")[1]) is value
    flat = flatten(config)
    assert flat[field] == value.value
    assert unflatten(LearnerConfig, flat) == config
    parser = argparse.ArgumentParser(allow_abbrev=False)
    add_arguments(parser, LearnerConfig, {})
    overrides = overrides_from_args(parser.parse_args([f"--{field}", value.value]), LearnerConfig)
    assert overrides == {field: value.value}


def test_update_settings_are_ros_parameters(ros_node: object) -> None:
    """``-p ddpg.matmul_precision:=fp32`` and ``-p ddpg.update_path:=fused`` reach the learner node's
    config (declare_learner_config)."""
    import rclpy
    from rclpy.parameter import Parameter

    from pher_learner_node.node_support import declare_learner_config

    context = ros_node.context  # type: ignore[attr-defined]
    for index, (field, value) in enumerate(SETTINGS):
        node = rclpy.create_node(
            f"update_setting_{index}", context=context, parameter_overrides=[Parameter(field, value=value.value)]
        )
        try:
            assert getattr(declare_learner_config(node).ddpg, field.split(".")[1]) is value
        finally:
            node.destroy_node()


def test_a_bad_precision_names_the_field_and_the_choices() -> None:
    with pytest.raises(ValueError, match=r"ddpg.matmul_precision: 'fp16' is not one of fp32, bf32, bf16"):
        unflatten(LearnerConfig, {"ddpg.matmul_precision": "fp16"})


def test_a_record_that_predates_the_field_loads_as_fp32() -> None:
    """A checkpoint or config.yaml without ``ddpg.matmul_precision`` loads as fp32, the arithmetic it was
    trained in, not as today's default (which would resume it, or let config_search reuse it, as bf16)."""
    recorded = flatten(LearnerConfig())
    del recorded["ddpg.matmul_precision"]
    assert unflatten_recorded(LearnerConfig, recorded).ddpg.matmul_precision is MatmulPrecision.FP32
    recorded["ddpg.matmul_precision"] = "bf32"
    assert unflatten_recorded(LearnerConfig, recorded).ddpg.matmul_precision is MatmulPrecision.BF32
