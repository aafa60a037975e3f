"""The arithmetic of the learner update's matrix products (``ddpg.matmul_precision``).

    with update_precision(MatmulPrecision.BF16):
        ...forward passes and backward...

* ``FP32``: nothing changes (the reference).
* ``BF32``: ``torch.backends.mkldnn.matmul.fp32_precision = "bf16"`` for the block, restored after
  it: float32 tensors, oneDNN GEMMs with bf16 operands and float32 accumulation (AMX where the CPU
  has it). The switch is process-wide while the block runs.
* ``BF16``: CPU autocast to bfloat16 for the block. :class:`~pher_learner_node.agent.networks.OutputLayer`
  leaves autocast for the last layer of each network, so the hidden layers run in bf16 and the
  output layers in float32 (per-layer precision). Parameters, gradients, Adam state and targets
  stay float32.

bf16 operands carry 8 significant bits (relative rounding ≤ 2^-9 ≈ 0.2 %); every product is
accumulated in float32, so a layer's error is ≈ 2^-9 √(fan-in)-scaled noise, not a lost update.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

import torch

from pher_learner_node.config import MatmulPrecision


def emulation_warning(precision: MatmulPrecision, native_bf16: bool) -> str | None:
    """The warning for a bf16/bf32 setting on a CPU without native bf16 (None where there is nothing to say).

    Without AVX512-BF16 or AMX, oneDNN emulates bf16 through float32 conversions, so a ``bf16``
    update is slower than ``fp32`` there (30-60x on an AVX2-only CPU, measured), and ``bf32`` gains nothing
    (its speed-up was measured on AMX; docs/performance.md). There the default is fp32 (:func:`~pher_learner_node.config.fastest_matmul_precision`).
    """
    if precision is MatmulPrecision.FP32 or native_bf16:
        return None
    effect = ("the bf32 GEMMs gain nothing over fp32" if precision is MatmulPrecision.BF32
              else "bf16 GEMMs are emulated, slower than fp32 (30-60x on an AVX2-only CPU)")  # fmt: skip
    return (f"ddpg.matmul_precision {precision.value}: this CPU has no native bf16 (AVX512-BF16 or AMX), so "
            f"{effect}; pass --ddpg.matmul_precision fp32 (-p ddpg.matmul_precision:=fp32 on the learner "
            f"node), the default on this CPU")  # fmt: skip


@contextlib.contextmanager
def _bf32() -> Iterator[None]:
    matmul: Any = torch.backends.mkldnn.matmul  # type: ignore[attr-defined]  # torch >= 2.9, untyped
    previous = matmul.fp32_precision
    matmul.fp32_precision = "bf16"
    try:
        yield
    finally:
        matmul.fp32_precision = previous


def update_precision(precision: MatmulPrecision) -> contextlib.AbstractContextManager[None]:
    """The context in which an update's forward and backward passes run."""
    if precision is MatmulPrecision.FP32:
        return contextlib.nullcontext()
    if precision is MatmulPrecision.BF32:
        return _bf32()
    if precision is MatmulPrecision.BF16:
        return torch.autocast("cpu", dtype=torch.bfloat16)
    raise ValueError(f"unknown matmul precision {precision!r}")
