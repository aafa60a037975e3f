"""DDPG's gradients written out by hand (``ddpg.update_path = fused``): no autograd graph.

The networks are MLPs (:func:`pher_learner_node.agent.networks.mlp`): for layers ``l = 1..L``

    h₀ = x,   z_l = h_{l-1} W_lᵀ + b_l,   h_l = relu(z_l) (l < L),   y = z_L

and for an upstream gradient ``g_L = ∂L/∂y`` the backward pass is

    ∂L/∂W_l = g_lᵀ h_{l-1}      ∂L/∂b_l = Σ_rows g_l      ∂L/∂h_{l-1} = g_l W_l
    g_{l-1} = ∂L/∂h_{l-1} ⊙ [h_{l-1} > 0]

With ``network.layer_norm`` a hidden layer is ``h_l = relu(n_l)``, ``n_l = γ_l ⊙ x̂_l + β_l``,
``x̂_l = (z_l - μ_l) ρ_l``, ``μ_l = mean(z_l)``, ``ρ_l = 1 / sqrt(var(z_l) + ε)`` over the H units of
each row, in float32 (z_l cast up), and the backward pass through it is, per row,

    ∂L/∂γ_l = Σ_rows ĝ ⊙ x̂_l      ∂L/∂β_l = Σ_rows ĝ      (ĝ = ∂L/∂n_l = ∂L/∂h_l ⊙ [h_l > 0])
    d = ĝ ⊙ γ_l,   ∂L/∂z_l = ρ_l (d - mean(d) - x̂_l mean(d ⊙ x̂_l))

cast to the compute dtype for the layer's GEMMs, as autograd's cast back from float32 does.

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

from dataclasses import dataclass, field
from typing import NamedTuple

import torch
from torch import nn

from pher_learner_node.agent.native_bf16 import bf16_supported


@dataclass(frozen=True)
class Gradients:
    """∂L/∂W_l and ∂L/∂b_l of every Linear layer, in layer order, float32; with LayerNorm also
    ∂L/∂γ_l and ∂L/∂β_l of every hidden layer's norm (empty lists without)."""

    weights: list[torch.Tensor]
    biases: list[torch.Tensor]
    norm_weights: list[torch.Tensor] = field(default_factory=list)
    norm_biases: list[torch.Tensor] = field(default_factory=list)

    def flat(self) -> list[torch.Tensor]:
        """In ``nn.Sequential.parameters()`` order (weight, bias per layer; then γ, β of its norm)."""
        flat = [g for pair in zip(self.weights, self.biases, strict=True) for g in pair]
        for index in reversed(range(len(self.norm_weights))):  # layer l's norm follows its bias
            flat[2 * index + 2 : 2 * index + 2] = [self.norm_weights[index], self.norm_biases[index]]
        return flat


def linear_layers(network: nn.Module) -> list[nn.Linear]:
    """The Linear layers of an Actor or Critic MLP, input to output."""
    layers = [module for module in network.modules() if isinstance(module, nn.Linear)]
    if not layers:
        raise ValueError(f"{type(network).__name__} has no Linear layers")
    return layers


def norm_layers(network: nn.Module) -> list[nn.LayerNorm]:
    """The LayerNorm layers of an Actor or Critic MLP, input to output (none without layer_norm)."""
    return [module for module in network.modules() if isinstance(module, nn.LayerNorm)]


class LayerCast(NamedTuple):
    """One Linear layer's (weight, bias) in the compute dtype and, for a layer-normed hidden layer,
    its norm's float32 (γ, β, ε)."""

    weight: torch.Tensor
    bias: torch.Tensor
    norm: tuple[torch.Tensor, torch.Tensor, float] | None = None


Casts = list[LayerCast]
"""Every Linear layer's :class:`LayerCast`, input to output."""


def cast_layers(network: nn.Module, dtype: torch.dtype) -> Casts:
    """The network's hidden-layer parameters in ``dtype`` (float32 ones as detached views; the output
    layer and the LayerNorm parameters always float32). Made once per pass, or kept by the caller while
    the network is unchanged (the target networks between polyak updates). torch's version counters
    cannot tell: the fused Adam step changes parameters in place without bumping ``_version``."""
    layers, norms = linear_layers(network), norm_layers(network)
    if norms and len(norms) != len(layers) - 1:
        raise ValueError(f"{type(network).__name__} has {len(norms)} LayerNorms for {len(layers) - 1} hidden layers")
    casts = [
        LayerCast(
            layer.weight.detach().to(dtype),
            layer.bias.detach().to(dtype),
            (norms[index].weight.detach(), norms[index].bias.detach(), norms[index].eps) if norms else None,
        )
        for index, layer in enumerate(layers[:-1])
    ]
    return [*casts, LayerCast(layers[-1].weight.detach(), layers[-1].bias.detach())]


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
    """In-place ReLU; on bf16 a clamp of the int16 view (same bits as relu, ~4x faster on an AMX Xeon)."""
    if hidden.dtype is torch.bfloat16:
        hidden.view(torch.int16).clamp_min_(0)
        return hidden
    return hidden.relu_()


class _Norm:
    """The float32 LayerNorm ``n = γ ⊙ x̂ + β`` of one hidden layer (module docstring), keeping x̂ and ρ."""

    def __init__(self, z: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, eps: float) -> None:
        centred = z.float()
        centred = centred - centred.mean(-1, keepdim=True)
        self.rstd = torch.rsqrt(centred.square().mean(-1, keepdim=True) + eps)
        self.normalized = centred.mul_(self.rstd)
        self.weight = weight
        self.output = torch.addcmul(bias, self.normalized, weight)

    def backward(self, grad: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(∂L/∂z float32, ∂L/∂γ, ∂L/∂β) for ``grad = ∂L/∂n`` (float32)."""
        grad_weight = (grad * self.normalized).sum(0)
        grad_bias = grad.sum(0)
        scaled = grad * self.weight
        projection = (scaled * self.normalized).mean(-1, keepdim=True)
        grad_input = (scaled - scaled.mean(-1, keepdim=True)).sub_(self.normalized * projection).mul_(self.rstd)
        return grad_input, grad_weight, grad_bias


class _Pass:
    """One forward pass through an MLP, keeping what its backward pass needs.

    ``inputs[l]`` is the input of layer ``l`` (the compute dtype for the hidden layers, float32 for
    the output layer), ``activations[l]`` the ReLU output of hidden layer ``l`` (its mask; float32
    after a LayerNorm), ``norms[l]`` its LayerNorm (None without) and ``weights[l]`` the weight as
    the GEMM used it.
    """

    def __init__(self, casts: Casts, x: torch.Tensor, dtype: torch.dtype) -> None:
        self.dtype = dtype
        self.inputs: list[torch.Tensor] = []
        self.activations: list[torch.Tensor] = []
        self.norms: list[_Norm | None] = []
        self.weights: list[torch.Tensor] = []
        hidden = x.to(dtype)
        activation = hidden
        for weight, bias, norm in casts[:-1]:
            self.inputs.append(hidden)
            self.weights.append(weight)
            if norm is None:
                self.norms.append(None)
                activation = hidden = _relu_(_linear(hidden, weight, bias))
            else:  # relu in float32 on the float32 norm, cast for the next hidden layer's GEMM
                layer_norm = _Norm(_linear(hidden, weight, bias), *norm)
                self.norms.append(layer_norm)
                activation = layer_norm.output.relu_()
                hidden = activation.to(dtype)
            self.activations.append(activation)
        weight, bias, _ = casts[-1]
        hidden = activation.float()
        self.inputs.append(hidden)
        self.weights.append(weight)
        self.output = torch.addmm(bias, hidden, weight.t())

    def backward(
        self, grad_output: torch.Tensor, weight_grads: bool = True, input_grad: bool = False
    ) -> tuple[Gradients | None, torch.Tensor | None]:
        """(∂L/∂θ if ``weight_grads``, ∂L/∂x float32 if ``input_grad``) for ``grad_output = ∂L/∂y``."""
        weights: list[torch.Tensor] = []
        biases: list[torch.Tensor] = []
        norm_weights: list[torch.Tensor] = []
        norm_biases: list[torch.Tensor] = []
        grad = grad_output
        last = len(self.inputs) - 1
        for index in reversed(range(last + 1)):
            norm = self.norms[index] if index < last else None
            if index < last and norm is None:  # ∂/∂z_l from ∂/∂h_l, through the ReLU
                grad = torch.ops.aten.threshold_backward(grad, self.activations[index], 0)
            elif norm is not None:  # through the float32 ReLU and LayerNorm, back to the GEMM's dtype
                grad = torch.ops.aten.threshold_backward(grad.float(), self.activations[index], 0)
                grad, grad_norm_weight, grad_norm_bias = norm.backward(grad)
                grad = grad.to(self.dtype)
                if weight_grads:
                    norm_weights.append(grad_norm_weight)
                    norm_biases.append(grad_norm_bias)
            if weight_grads:
                weights.append(torch.mm(grad.t(), self.inputs[index]).float())
                biases.append(grad.sum(0).float())
            if index == 0 and not input_grad:
                break
            weight = self.weights[index]  # ∂/∂(this layer's input) = grad W; an outer product for N = 1
            grad = grad * weight if weight.shape[0] == 1 else torch.mm(grad, weight)
            if index == last and not any(self.norms):  # the float32 output layer's input was cast up
                grad = grad.to(self.dtype)
        gradients = (
            Gradients(weights[::-1], biases[::-1], norm_weights[::-1], norm_biases[::-1]) if weight_grads else None
        )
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
    for parameter, grad in zip(network.parameters(), gradients.flat(), strict=True):
        parameter.grad = grad
    optimizer.step()
