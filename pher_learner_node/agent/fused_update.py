"""DDPG's gradients written out by hand (``ddpg.update_path = fused``): no autograd graph.

The networks are MLPs (:func:`pher_learner_node.agent.networks.mlp`): for layers ``l = 1..L``

    h₀ = x,   z_l = h_{l-1} W_lᵀ + b_l,   h_l = relu(z_l) (l < L),   y = z_L

and for an upstream gradient ``g_L = ∂L/∂y`` the backward pass is

    ∂L/∂W_l = g_lᵀ h_{l-1}      ∂L/∂b_l = Σ_rows g_l      ∂L/∂h_{l-1} = g_l W_l
    g_{l-1} = ∂L/∂h_{l-1} ⊙ [h_{l-1} > 0]

The losses are :mod:`pher_learner_node.agent.ddpg`'s, so the upstream gradients are

    critic:  L_Q = mean(w δ²),  δ = y - Q          ∂L_Q/∂Q = -2 w δ / B
    actor:   L_π = -mean(Q(x, π)) + λ mean(π²)     ∂L_π/∂Q = -1/B
             ∂L_π/∂π = (∂Q/∂a)(-1/B) + 2 λ π / (B·A),    π = tanh(u):  ∂L_π/∂u = ∂L_π/∂π (1 - π²)

The arithmetic is the autograd path's at the same ``ddpg.matmul_precision``: hidden layers in the
compute dtype (bf16 under ``bf16``, float32 otherwise), output layers in float32 on float32 inputs,
gradients handed to the float32 parameters as float32. What it saves (docs/performance.md): the
graph's bookkeeping and dispatch; ReLU on bf16 as a clamp of the int16 view (exact: a bf16 is
negative iff its sign bit, the int16 sign bit, is set); the bias copy of ``addmm`` (oneDNN's linear
adds it inside the GEMM); the target networks' casts between polyak updates.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from pher_learner_node.agent.precision import bf16_supported


@dataclass(frozen=True)
class Gradients:
    """∂L/∂W_l and ∂L/∂b_l of every Linear layer, in layer order, float32."""

    weights: list[torch.Tensor]
    biases: list[torch.Tensor]

    def flat(self) -> list[torch.Tensor]:
        """In ``nn.Sequential.parameters()`` order (weight, bias per layer)."""
        return [g for pair in zip(self.weights, self.biases, strict=True) for g in pair]


def linear_layers(network: nn.Module) -> list[nn.Linear]:
    """The Linear layers of an Actor or Critic MLP, input to output."""
    layers = [module for module in network.modules() if isinstance(module, nn.Linear)]
    if not layers:
        raise ValueError(f"{type(network).__name__} has no Linear layers")
    return layers


Casts = list[tuple[torch.Tensor, torch.Tensor]]
"""(weight, bias) of every Linear layer in the compute dtype, input to output."""


def cast_layers(network: nn.Module, dtype: torch.dtype) -> Casts:
    """The network's hidden-layer parameters in ``dtype`` (float32 ones as detached views; the output
    layer always float32). Made once per pass, or kept by the caller while the network is unchanged
    (the target networks between polyak updates). torch's version counters cannot tell: the fused
    Adam step changes parameters in place without bumping ``_version``."""
    layers = linear_layers(network)
    casts = [(layer.weight.detach().to(dtype), layer.bias.detach().to(dtype)) for layer in layers[:-1]]
    return [*casts, (layers[-1].weight.detach(), layers[-1].bias.detach())]


def _linear(inputs: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """``inputs Wᵀ + b``. On bf16 oneDNN's linear, which adds the bias inside the GEMM (addmm first
    copies the broadcast bias into the output: one more pass over a 1024×256 activation)."""
    if inputs.dtype is torch.bfloat16 and _ONEDNN_LINEAR is not None:
        output: torch.Tensor = _ONEDNN_LINEAR(inputs, weight, bias, "none", [], "")
        return output
    return torch.addmm(bias, inputs, weight.t())


_ONEDNN_LINEAR = getattr(getattr(torch.ops, "mkldnn", None), "_linear_pointwise", None) if bf16_supported() else None
"""oneDNN's fused linear (torch's own, used by inductor on CPU); None in builds without mkldnn and
on CPUs without native bf16, where it cannot build a bf16 primitive ("could not create a primitive
descriptor for the inner product forward propagation primitive") and addmm's emulation is used."""


def _relu_(hidden: torch.Tensor) -> torch.Tensor:
    """In-place ReLU; on bf16 a clamp of the int16 view (same bits as relu, ~4x faster here)."""
    if hidden.dtype is torch.bfloat16:
        hidden.view(torch.int16).clamp_min_(0)
        return hidden
    return hidden.relu_()


class _Pass:
    """One forward pass through an MLP, keeping what its backward pass needs.

    ``inputs[l]`` is the input of layer ``l`` (the compute dtype for the hidden layers, float32 for
    the output layer), ``activations[l]`` the ReLU output of hidden layer ``l`` (its mask) and
    ``weights[l]`` the weight as the GEMM used it.
    """

    def __init__(self, casts: Casts, x: torch.Tensor, dtype: torch.dtype) -> None:
        self.dtype = dtype
        self.inputs: list[torch.Tensor] = []
        self.activations: list[torch.Tensor] = []
        self.weights: list[torch.Tensor] = []
        hidden = x.to(dtype)
        for weight, bias in casts[:-1]:
            self.inputs.append(hidden)
            self.weights.append(weight)
            hidden = _relu_(_linear(hidden, weight, bias))
            self.activations.append(hidden)
        weight, bias = casts[-1]
        hidden = hidden.float()
        self.inputs.append(hidden)
        self.weights.append(weight)
        self.output = torch.addmm(bias, hidden, weight.t())

    def backward(
        self, grad_output: torch.Tensor, weight_grads: bool = True, input_grad: bool = False
    ) -> tuple[Gradients | None, torch.Tensor | None]:
        """(∂L/∂θ if ``weight_grads``, ∂L/∂x float32 if ``input_grad``) for ``grad_output = ∂L/∂y``."""
        weights: list[torch.Tensor] = []
        biases: list[torch.Tensor] = []
        grad = grad_output
        last = len(self.inputs) - 1
        for index in reversed(range(last + 1)):
            if index < last:  # ∂/∂z_l from ∂/∂h_l, through the ReLU
                grad = torch.ops.aten.threshold_backward(grad, self.activations[index], 0)
            if weight_grads:
                weights.append(torch.mm(grad.t(), self.inputs[index]).float())
                biases.append(grad.sum(0).float())
            if index == 0 and not input_grad:
                break
            weight = self.weights[index]  # ∂/∂(this layer's input) = grad W; an outer product for N = 1
            grad = grad * weight if weight.shape[0] == 1 else torch.mm(grad, weight)
            if index == last:  # the float32 output layer's input was cast up from the compute dtype
                grad = grad.to(self.dtype)
        gradients = Gradients(weights[::-1], biases[::-1]) if weight_grads else None
        return gradients, (grad.float() if input_grad else None)


def forward(casts: Casts, x: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    """The MLP's output ``y`` (float32) for the parameters ``casts`` (:func:`cast_layers`)."""
    with torch.no_grad():
        return _Pass(casts, x, dtype).output


def critic_gradients(
    critic: nn.Module,
    target: torch.Tensor,
    inputs: torch.Tensor,
    action: torch.Tensor,
    weight: torch.Tensor,
    dtype: torch.dtype,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, Gradients]:
    """(L_Q, δ, Q, ∂L_Q/∂θ_Q) for TD targets ``target`` (float32, one per row)."""
    with torch.no_grad():
        forward_pass = _Pass(cast_layers(critic, dtype), torch.cat([inputs, action], dim=-1), dtype)
        q = forward_pass.output.squeeze(-1)
        td_error = target - q
        loss = (weight * td_error.square()).mean()
        grad_q = (-2.0 / q.shape[0]) * weight * td_error
        gradients, _ = forward_pass.backward(grad_q.unsqueeze(-1))
    assert gradients is not None
    return loss, td_error, q, gradients


def actor_gradients(
    actor: nn.Module, critic: nn.Module, inputs: torch.Tensor, action_l2: float, dtype: torch.dtype
) -> tuple[torch.Tensor, Gradients]:
    """(L_π, ∂L_π/∂θ_π) with the critic held fixed (its weight gradients are never formed)."""
    with torch.no_grad():
        actor_pass = _Pass(cast_layers(actor, dtype), inputs, dtype)
        pi = torch.tanh(actor_pass.output)
        critic_pass = _Pass(cast_layers(critic, dtype), torch.cat([inputs, pi], dim=-1), dtype)
        q = critic_pass.output.squeeze(-1)
        rows, actions = pi.shape
        loss = -q.mean() + action_l2 * pi.square().mean()
        grad_q = torch.full_like(critic_pass.output, -1.0 / rows)
        _, grad_critic_input = critic_pass.backward(grad_q, weight_grads=False, input_grad=True)
        assert grad_critic_input is not None
        grad_pi = grad_critic_input[:, -actions:] + (2.0 * action_l2 / (rows * actions)) * pi
        gradients, _ = actor_pass.backward(grad_pi * (1.0 - pi.square()))
    assert gradients is not None
    return loss, gradients


def apply(optimizer: torch.optim.Optimizer, network: nn.Module, gradients: Gradients) -> None:
    """Hand ``gradients`` to ``network``'s parameters and take one optimizer step."""
    parameters = [p for layer in linear_layers(network) for p in (layer.weight, layer.bias)]
    for parameter, grad in zip(parameters, gradients.flat(), strict=True):
        parameter.grad = grad
    optimizer.step()
