"""A vectorized sum tree: batched leaf updates and stratified proportional sampling.

Layout: a complete binary tree in one float64 array of ``2L`` entries, ``L`` the smallest power of
two >= capacity; node 1 is the root, node ``n`` has children ``2n`` and ``2n+1``, leaf ``i`` is
node ``L + i``. Invariant: every internal node equals ``tree[2n] + tree[2n+1]`` exactly, because
updates recompute parents from their children (never by adding deltas). Hence rebuilding the tree
from its leaves gives a bit-identical array, which is what checkpoints rely on.

Sampling ``find_prefix(u)`` returns, for each u in ``[0, total)``, the leaf i with
``Σ_{j<i} v_j <= u < Σ_{j<=i} v_j``. Stratified sampling draws ``u_b = (b + U_b) total / B`` for
b = 0..B-1, so the batch covers the mass evenly and ``P(i) = v_i / total`` for each draw.
All operations loop over the ``log2 L`` levels, never over samples (an update recomputes the levels
narrower than twice its batch whole, which gives the same array).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]


class SumTree:
    """Sum tree over ``capacity`` non-negative leaf values (all 0 initially)."""

    def __init__(self, capacity: int) -> None:
        if not isinstance(capacity, int) or capacity < 1:
            raise ValueError(f"SumTree capacity must be a positive int, got {capacity!r}")
        self.capacity = capacity
        self._leaf_base = 1 << max(0, (capacity - 1).bit_length())
        self._depth = self._leaf_base.bit_length() - 1
        self._tree: FloatArray = np.zeros(2 * self._leaf_base, dtype=np.float64)

    @property
    def total(self) -> float:
        """Sum of all leaves."""
        return float(self._tree[1])

    @property
    def leaves(self) -> FloatArray:
        """Read-only view of the ``capacity`` leaf values."""
        view = self._tree[self._leaf_base : self._leaf_base + self.capacity]
        view.flags.writeable = False
        return view

    def _check_indices(self, indices: npt.ArrayLike) -> IntArray:
        idx = np.asarray(indices)
        if idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer):
            raise ValueError(f"SumTree indices must be a 1-D int array, got {idx.dtype} {idx.shape}")
        if idx.size and (idx.min() < 0 or idx.max() >= self.capacity):
            raise IndexError(f"SumTree index out of range [0, {self.capacity}): min {idx.min()} max {idx.max()}")
        return idx.astype(np.int64, copy=False)

    def get(self, indices: npt.ArrayLike) -> FloatArray:
        """Leaf values at ``indices``."""
        idx = self._check_indices(indices)
        return self._tree[idx + self._leaf_base]

    def update(self, indices: npt.ArrayLike, values: npt.ArrayLike) -> None:
        """Set leaves ``indices`` to ``values`` (scalar or one per index) and refresh their ancestors.

        With duplicate indices the last value wins.
        """
        idx = self._check_indices(indices)
        vals = np.broadcast_to(np.asarray(values, dtype=np.float64), idx.shape)
        if vals.size and (not np.all(np.isfinite(vals)) or vals.min() < 0):
            raise ValueError("SumTree values must be finite and >= 0")
        if idx.size == 0:
            return
        if idx.size > 1:
            # keep the last occurrence of each index
            reversed_idx = idx[::-1]
            unique, first = np.unique(reversed_idx, return_index=True)
            idx, vals = unique, vals[::-1][first]
        nodes = idx + self._leaf_base
        tree = self._tree
        tree[nodes] = vals
        # Levels wider than ~2 nodes per update: refresh only the changed nodes. Narrower (top)
        # levels: recompute the whole level from its children, one strided add instead of a
        # gather-add-scatter of idx.size nodes; every node gets left + right either way, so the
        # array is the same bit for bit.
        width = self._leaf_base
        while width > 1 and width > 2 * nodes.size:
            nodes >>= 1
            left = nodes << 1
            tree[nodes] = tree[left] + tree[left + 1]
            width >>= 1
        self._recompute_levels(width)

    def rebuild(self, leaves: npt.ArrayLike) -> None:
        """Replace all leaves (length ``capacity``) and recompute every internal node."""
        values = np.asarray(leaves, dtype=np.float64)
        if values.shape != (self.capacity,):
            raise ValueError(f"SumTree.rebuild expects {self.capacity} leaves, got shape {values.shape}")
        if not np.all(np.isfinite(values)) or (values.size and values.min() < 0):
            raise ValueError("SumTree values must be finite and >= 0")
        tree = self._tree
        tree[:] = 0.0
        tree[self._leaf_base : self._leaf_base + self.capacity] = values
        self._recompute_levels(self._leaf_base)

    def _recompute_levels(self, width: int) -> None:
        """Every node above the level of ``width`` nodes (nodes ``width .. 2 width - 1``), whole
        levels at a time: ``tree[n] = tree[2n] + tree[2n+1]``, one strided add per level."""
        tree = self._tree
        while width > 1:
            np.add(tree[width : 2 * width : 2], tree[width + 1 : 2 * width : 2], out=tree[width // 2 : width])
            width >>= 1

    def find_prefix(self, mass: npt.ArrayLike) -> IntArray:
        """Leaf index whose cumulative-sum interval contains each ``mass`` (see module docstring).

        A plain descent (go right iff the residual >= the left child's sum) is used first. Rounding
        can make a residual exceed its subtree's sum and end on a zero leaf; those rare rows are
        redone by :meth:`_find_prefix_guarded`, so a zero leaf is never returned while the total
        is positive.
        """
        if self.total <= 0.0:
            raise ValueError("SumTree is empty (total priority 0): nothing to sample")
        values = np.array(mass, dtype=np.float64, copy=True).reshape(-1)
        tree = self._tree
        nodes = np.ones(values.shape, dtype=np.int64)
        for _ in range(self._depth):
            nodes <<= 1
            left_sum = tree[nodes]
            go_right = values >= left_sum
            np.subtract(values, left_sum, out=values, where=go_right)
            nodes += go_right
        empty = tree[nodes] <= 0.0
        if empty.any():
            nodes[empty] = self._find_prefix_guarded(np.asarray(mass, np.float64).reshape(-1)[empty])
        return nodes - self._leaf_base

    def _find_prefix_guarded(self, mass: FloatArray) -> IntArray:
        """Descent that never enters an empty subtree and clamps the residual below the chosen
        child's sum; returns node numbers (not leaf indices)."""
        values = np.array(mass, dtype=np.float64, copy=True)
        tree = self._tree
        nodes = np.ones(values.shape, dtype=np.int64)
        for _ in range(self._depth):
            left = 2 * nodes
            left_sum = tree[left]
            right_sum = tree[left + 1]
            go_right = ((values >= left_sum) & (right_sum > 0.0)) | (left_sum <= 0.0)
            values = np.where(go_right, values - left_sum, values)
            chosen = np.where(go_right, right_sum, left_sum)
            values = np.minimum(values, np.nextafter(chosen, 0.0))
            nodes = left + go_right
        return nodes

    def sample_stratified(self, batch_size: int, rng: np.random.Generator) -> IntArray:
        """``batch_size`` leaves, one from each of ``batch_size`` equal slices of the total mass."""
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        segment = self.total / batch_size
        mass = (np.arange(batch_size, dtype=np.float64) + rng.random(batch_size)) * segment
        return self.find_prefix(mass)
