"""Running mean/std normalizer of observations and goals (OpenAI baselines' Normalizer).

With float64 running sums over all values seen, ``n``, ``S = Σx`` and ``Q = Σx²``:

    mean = S / n,   std = sqrt(max(eps², Q/n - mean²)),   norm(x) = clip((x - mean) / std, -c, c)

(baselines: eps = 0.01, c = 5). Before any update mean = 0 and std = 1.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def normalize(values: npt.NDArray[Any], mean: FloatArray, std: FloatArray, clip: float) -> npt.NDArray[np.float32]:
    """``clip((values - mean) / std, -clip, clip)`` in float64, returned as float32."""
    scaled = (np.asarray(values, dtype=np.float64) - mean) / std
    return np.clip(scaled, -clip, clip).astype(np.float32)


class Normalizer:
    """Running statistics of vectors of length ``size``."""

    def __init__(self, size: int, eps: float = 0.01, clip: float = 5.0) -> None:
        if size < 1:
            raise ValueError(f"Normalizer size must be >= 1, got {size}")
        if eps <= 0 or clip <= 0:
            raise ValueError(f"Normalizer eps and clip must be > 0, got eps={eps} clip={clip}")
        self.size = size
        self.eps = eps
        self.clip = clip
        self.sum: FloatArray = np.zeros(size, np.float64)
        self.sum_squares: FloatArray = np.zeros(size, np.float64)
        self.count = 0
        self.mean: FloatArray = np.zeros(size, np.float64)
        self.std: FloatArray = np.ones(size, np.float64)

    def update(self, values: npt.ArrayLike) -> None:
        """Add rows ``values[N, size]`` to the statistics and recompute mean and std."""
        array = np.asarray(values, dtype=np.float64).reshape(-1, self.size)
        if not np.all(np.isfinite(array)):
            raise ValueError("Normalizer.update: values contain NaN or inf")
        self.sum += array.sum(axis=0)
        self.sum_squares += np.square(array).sum(axis=0)
        self.count += array.shape[0]
        if self.count:
            self.mean = self.sum / self.count
            variance = self.sum_squares / self.count - np.square(self.mean)
            self.std = np.sqrt(np.maximum(self.eps**2, variance))

    def normalize(self, values: npt.NDArray[Any]) -> npt.NDArray[np.float32]:
        return normalize(values, self.mean, self.std, self.clip)

    def state_dict(self) -> dict[str, object]:
        return {
            "sum": self.sum.copy(),
            "sum_squares": self.sum_squares.copy(),
            "count": self.count,
            "mean": self.mean.copy(),
            "std": self.std.copy(),
        }

    def load_state_dict(self, state: Mapping[str, object]) -> None:
        for name in ("sum", "sum_squares", "mean", "std"):
            array = np.asarray(state[name], dtype=np.float64)
            if array.shape != (self.size,):
                raise ValueError(f"normalizer state {name} has shape {array.shape}, expected ({self.size},)")
            setattr(self, name, array.copy())
        self.count = int(state["count"])  # type: ignore[call-overload]
