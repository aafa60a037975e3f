"""``ddpg.update_path = fused``: the hand-written gradients against torch autograd, layer by layer and
for a whole update, at every ``ddpg.matmul_precision``; the bf16 ReLU; the setting's mirroring."""

from __future__ import annotations

import pytest
import torch

from pher_learner_node.agent import fused_update
from pher_learner_node.agent.ddpg import DDPG
from pher_learner_node.agent.networks import Actor, Critic
from pher_learner_node.agent.precision import update_precision
from pher_learner_node.config import DDPGConfig, LearnerConfig, MatmulPrecision, NetworkConfig, UpdatePath
from pher_learner_node.episode import EpisodeDims
from pher_learner_node.params import flatten, unflatten, unflatten_recorded
from pher_learner_node.replay.her import TransitionBatch
from tests.pher_learner_node.helpers import random_batch

DIMS = EpisodeDims(observation=25, goal=3, action=4)  # FetchPush's sizes


def rows(size: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """(network inputs, actions, TD targets, IS weights)."""
    generator = torch.Generator().manual_seed(seed)
    inputs = torch.randn(size, DIMS.observation + DIMS.goal, generator=generator)
    action = torch.rand(size, DIMS.action, generator=generator) * 2 - 1
    target = -5.0 * torch.rand(size, generator=generator)
    weight = 0.2 + 0.8 * torch.rand(size, generator=generator)
    return inputs, action, target, weight


def networks(hidden_layers: int, hidden_size: int, layer_norm: bool = False) -> tuple[Actor, Critic]:
    """Seeded networks; a LayerNorm's γ, β are drawn away from their (1, 0) init so that both reach the gradients."""
    torch.manual_seed(1)
    network = NetworkConfig(hidden_size=hidden_size, hidden_layers=hidden_layers, layer_norm=layer_norm)
    actor, critic = Actor(DIMS, network), Critic(DIMS, network)
    with torch.no_grad():
        critic.net[-1].bias.fill_(-2.0)  # type: ignore[union-attr]
        for norm in fused_update.norm_layers(actor) + fused_update.norm_layers(critic):
            norm.weight.uniform_(0.5, 1.5)
            norm.bias.uniform_(-0.2, 0.2)
    return actor, critic


def autograd_critic(critic: Critic, target: torch.Tensor, inputs: torch.Tensor, action: torch.Tensor,
                    weight: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:  # fmt: skip
    critic.zero_grad(set_to_none=True)
    loss = (weight * (target - critic(inputs, action)).square()).mean()
    loss.backward()
    return loss.detach(), [p.grad.clone() for p in critic.parameters()]  # type: ignore[union-attr]


def autograd_actor(
    actor: Actor, critic: Critic, inputs: torch.Tensor, action_l2: float
) -> tuple[torch.Tensor, list[torch.Tensor]]:
    actor.zero_grad(set_to_none=True)
    critic.requires_grad_(False)
    pi = actor(inputs)
    loss = -critic(inputs, pi).mean() + action_l2 * pi.square().mean()
    loss.backward()
    critic.requires_grad_(True)
    return loss.detach(), [p.grad.clone() for p in actor.parameters()]  # type: ignore[union-attr]


def relative_error(a: list[torch.Tensor], b: list[torch.Tensor]) -> float:
    flat_a, flat_b = torch.cat([t.flatten() for t in a]), torch.cat([t.flatten() for t in b])
    return float((flat_a - flat_b).norm() / flat_b.norm())


@pytest.mark.parametrize("layer_norm", [False, True])
@pytest.mark.parametrize(("hidden_layers", "hidden_size"), [(1, 8), (2, 16), (3, 256)])
def test_fp32_gradients_equal_autograd(hidden_layers: int, hidden_size: int, layer_norm: bool) -> None:
    """The backward pass written out matches autograd to float32 rounding (measured ≤ 3e-7 relative;
    bound 1e-5) for the critic loss, the actor loss (through the frozen critic, with the action
    penalty and the tanh) and for 1-3 hidden layers, with and without LayerNorm (its γ and β
    gradients included, in parameter order)."""
    actor, critic = networks(hidden_layers, hidden_size, layer_norm)
    inputs, action, target, weight = rows(256)
    loss_ref, grads_ref = autograd_critic(critic, target, inputs, action, weight)
    loss, td, q, grads = fused_update.critic_gradients(critic, target, inputs, action, weight, torch.float32)
    assert float(loss) == pytest.approx(float(loss_ref), rel=1e-6)
    torch.testing.assert_close(td, target - q)
    assert relative_error(grads.flat(), grads_ref) <= 1e-5
    for grad, ref in zip(grads.flat(), grads_ref, strict=True):
        assert grad.shape == ref.shape and grad.dtype == torch.float32
        torch.testing.assert_close(grad, ref, rtol=1e-4, atol=1e-6)
    loss_ref, grads_ref = autograd_actor(actor, critic, inputs, action_l2=0.7)
    loss, actor_grads = fused_update.actor_gradients(actor, critic, inputs, 0.7, torch.float32)
    assert float(loss) == pytest.approx(float(loss_ref), rel=1e-6)
    for grad, ref in zip(actor_grads.flat(), grads_ref, strict=True):
        torch.testing.assert_close(grad, ref, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("layer_norm", [False, True])
def test_bf16_gradients_match_autocast_autograd(layer_norm: bool) -> None:
    """At bf16 the fused pass does the autograd path's arithmetic (bf16 hidden layers, float32 output
    layers, float32 LayerNorm and its ReLU); the kernels' summation and rounding order differ.
    Measured relative gradient error against autocast autograd 1.8e-3 (2.1-2.2e-3 with LayerNorm;
    bound 5e-3); each is 3-6e-3 from fp32."""
    actor, critic = networks(3, 256, layer_norm)
    inputs, action, target, weight = rows(1024)
    with update_precision(MatmulPrecision.BF16):
        _, critic_ref = autograd_critic(critic, target, inputs, action, weight)
        _, actor_ref = autograd_actor(actor, critic, inputs, 1.0)
    _, _, _, critic_grads = fused_update.critic_gradients(critic, target, inputs, action, weight, torch.bfloat16)
    _, actor_grads = fused_update.actor_gradients(actor, critic, inputs, 1.0, torch.bfloat16)
    assert relative_error(critic_grads.flat(), critic_ref) <= 5e-3
    assert relative_error(actor_grads.flat(), actor_ref) <= 5e-3
    _, critic_fp32 = autograd_critic(critic, target, inputs, action, weight)
    assert relative_error(critic_grads.flat(), critic_fp32) > 1e-5, "the bf16 pass ran in float32"


def batch(size: int = 1024) -> TransitionBatch:
    return random_batch(DIMS, size=size)


def updated(
    path: UpdatePath,
    precision: MatmulPrecision,
    updates: int = 3,
    network: NetworkConfig | None = None,
    batch_rows: int = 1024,
) -> tuple[list[dict[str, float]], DDPG]:
    torch.manual_seed(0)
    agent = DDPG(DDPGConfig(matmul_precision=precision, update_path=path), network or NetworkConfig(), DIMS)
    with torch.no_grad():
        for critic in (agent.critic, agent.critic_target):
            critic.net[-1].bias.fill_(-5.0)  # type: ignore[union-attr]
    metrics = []
    for _ in range(updates):
        metrics.append(agent.update(batch(batch_rows))[0])
        agent.update_targets()
    return metrics, agent


@pytest.mark.parametrize("layer_norm", [False, True])
@pytest.mark.parametrize("precision", list(MatmulPrecision))
def test_fused_updates_follow_the_autograd_updates(precision: MatmulPrecision, layer_norm: bool) -> None:
    """Three whole updates (critic step, actor step on the updated critic, polyak) on the defaults'
    3x256 networks, with and without LayerNorm: the losses agree and the parameters (the norms' γ, β
    included) stay together. Measured: fp32 1e-7 on the losses and 1e-8 on the parameters (bounds
    1e-6); bf32 identical; bf16, on 256-row batches (1024 elsewhere; emulated bf16 is 30-60x slower on an
    AVX2-only CPU), 1.3e-4 on the losses and 1.2e-3 on the parameters (bounds 1e-3 and 5e-3).
    With LayerNorm at fp32 the parameters drift apart more, 3.4e-6 after three updates (bound 1e-5),
    with aten's own LayerNorm backward as much as with the one written out: a norm makes each row's
    ∂L/∂z sum to zero, so many gradient elements are near zero, where Adam's first steps
    (≈ lr g / |g|) turn their float32 rounding differences into whole-step differences."""
    network = NetworkConfig(layer_norm=layer_norm)
    rows = 256 if precision is MatmulPrecision.BF16 else 1024
    reference_metrics, reference = updated(UpdatePath.AUTOGRAD, precision, network=network, batch_rows=rows)
    metrics, agent = updated(UpdatePath.FUSED, precision, network=network, batch_rows=rows)
    loss_tolerance, parameter_tolerance = (1e-6, 1e-6) if precision is MatmulPrecision.FP32 else (1e-3, 5e-3)
    if layer_norm and precision is MatmulPrecision.FP32:
        parameter_tolerance = 1e-5
    for ours, theirs in zip(metrics, reference_metrics, strict=True):
        for name, value in theirs.items():
            assert ours[name] == pytest.approx(value, rel=loss_tolerance, abs=1e-7), name
    for name in ("actor", "critic", "actor_target", "critic_target"):
        ours_params = torch.cat([p.detach().flatten() for p in getattr(agent, name).parameters()])
        theirs_params = torch.cat([p.detach().flatten() for p in getattr(reference, name).parameters()])
        assert float((ours_params - theirs_params).norm() / theirs_params.norm()) <= parameter_tolerance, name
    assert {v.dtype for s in agent.critic_optimizer.state.values() for v in s.values() if v.dim()} == {torch.float32}


def test_bf16_relu_is_exact() -> None:
    """The int16 clamp gives torch.relu's values on bf16, zeros and infinities included."""
    values = torch.cat([torch.randn(4096) * 10.0 ** torch.randint(-30, 30, (4096,)),
                        torch.tensor([0.0, -0.0, float("inf"), float("-inf"), 1e-40, -1e-40])]).bfloat16()  # fmt: skip
    ours = fused_update._relu_(values.clone())
    assert torch.equal(ours.float(), torch.relu(values).float())
    assert not torch.signbit(ours.float()).any()


def test_networks_without_linear_layers_are_refused() -> None:
    with pytest.raises(ValueError, match="no Linear layers"):
        fused_update.linear_layers(torch.nn.ReLU())


def test_a_record_that_predates_the_field_loads_as_autograd() -> None:
    recorded = flatten(LearnerConfig(ddpg=DDPGConfig(update_path=UpdatePath.FUSED)))
    del recorded["ddpg.update_path"]
    assert unflatten_recorded(LearnerConfig, recorded).ddpg.update_path is UpdatePath.AUTOGRAD
    with pytest.raises(ValueError, match=r"ddpg.update_path: 'jit' is not one of autograd, fused"):
        unflatten(LearnerConfig, {"ddpg.update_path": "jit"})


def test_target_casts_are_dropped_whenever_the_targets_change() -> None:
    """update_targets and load_state_dict drop the target networks' cached bf16 casts. A cache keyed on
    torch's ``_version`` would keep stale weights, since the fused Adam step does not bump ``_version``
    (the actor loss drifts by 4 % in three updates with such a cache)."""
    layer = torch.nn.Linear(3, 2)
    optimizer = torch.optim.Adam(layer.parameters(), fused=True)
    layer.weight.grad, layer.bias.grad = torch.ones(2, 3), torch.ones(2)
    version = layer.weight._version
    optimizer.step()
    assert layer.weight._version == version, "torch now bumps _version in fused Adam: a version cache would work"
    _, agent = updated(UpdatePath.FUSED, MatmulPrecision.BF16, updates=1)
    assert agent._target_casts is None  # updated() polyak-updates after each update
    agent.update(batch())
    assert agent._target_casts is not None
    cached_critic = agent._target_casts[1]
    assert torch.equal(cached_critic[0][0], agent.critic_target.net[0].weight.detach().bfloat16())
    agent.load_state_dict(agent.state_dict())
    assert agent._target_casts is None


def test_layer_norm_gradients_flatten_in_parameter_order() -> None:
    """``Gradients.flat`` puts each hidden layer's γ, β right after its Linear's bias, the order of
    ``parameters()`` that the optimizer step pairs them with; a network whose LayerNorms do not
    match its hidden layers is refused."""
    actor, critic = networks(2, 8, layer_norm=True)
    _, gradients = fused_update.actor_gradients(actor, critic, rows(16)[0], 1.0, torch.float32)
    assert [g.shape for g in gradients.flat()] == [p.shape for p in actor.parameters()]
    assert len(gradients.norm_weights) == len(gradients.norm_biases) == 2
    with pytest.raises(ValueError, match="1 LayerNorms for 2 hidden layers"):
        fused_update.cast_layers(torch.nn.Sequential(actor.net[0], *list(actor.net)[2:]), torch.float32)
