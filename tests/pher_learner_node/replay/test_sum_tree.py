"""Sum tree: exact prefix sums, updates, sampling frequencies (chi-square)."""

from __future__ import annotations

import numpy as np
import pytest

from pher_learner_node.replay.sum_tree import SumTree
from tests.pher_learner_node.helpers import CHI_SQUARE_999, chi_square, wilson_hilferty_999


def test_chi_square_table_matches_approximation() -> None:
    for dof, value in CHI_SQUARE_999.items():
        assert abs(wilson_hilferty_999(dof) - value) < 0.2


@pytest.mark.parametrize("capacity", [5, 8, 13])
def test_exact_prefix_indices_small_tree(capacity: int) -> None:
    tree = SumTree(capacity)
    leaves = np.zeros(capacity)
    leaves[:5] = [1.0, 0.0, 2.0, 3.0, 0.0]
    tree.update(np.arange(capacity), leaves)
    assert tree.total == 6.0
    mass = np.array([0.0, 0.5, 0.999, 1.0, 2.999, 3.0, 5.999, np.nextafter(6.0, 0)])
    np.testing.assert_array_equal(tree.find_prefix(mass), [0, 0, 0, 2, 2, 3, 3, 3])


def test_update_recomputes_ancestors_and_last_duplicate_wins() -> None:
    tree = SumTree(4)
    tree.update(np.array([0, 1, 2, 3]), [1.0, 2.0, 3.0, 4.0])
    tree.update(np.array([1, 1, 3]), [5.0, 0.5, 0.0])
    np.testing.assert_array_equal(tree.leaves, [1.0, 0.5, 3.0, 0.0])
    assert tree.total == 4.5
    np.testing.assert_array_equal(tree.find_prefix([0.9, 1.2, 1.6, 4.4]), [0, 1, 2, 2])


def test_capacity_one_and_validation() -> None:
    tree = SumTree(1)
    tree.update(np.array([0]), 2.0)
    np.testing.assert_array_equal(tree.find_prefix([0.0, 1.9]), [0, 0])
    with pytest.raises(IndexError, match="out of range"):
        tree.update(np.array([1]), 1.0)
    with pytest.raises(ValueError, match="finite"):
        tree.update(np.array([0]), -1.0)
    with pytest.raises(ValueError, match="empty"):
        SumTree(3).find_prefix([0.0])


@pytest.mark.parametrize("batch", [1, 2, 37, 700, 5000])
def test_rebuild_is_bit_identical_to_incremental_updates(batch: int) -> None:
    """Also the check of update()'s whole-level recompute of the top levels (narrower than twice the
    batch): for every batch size, incremental updates leave the array a rebuild from the leaves gives."""
    rng = np.random.default_rng(3)
    tree = SumTree(1000)
    for _ in range(50):
        idx = rng.integers(0, 1000, size=batch)
        tree.update(idx, rng.random(batch) ** 3)
    rebuilt = SumTree(1000)
    rebuilt.rebuild(tree.leaves)
    assert rebuilt._tree.tobytes() == tree._tree.tobytes()


def test_zero_leaves_never_sampled_even_at_mass_edges() -> None:
    tree = SumTree(7)
    tree.update(np.arange(7), [0.1, 0.0, 1e-12, 0.0, 0.3, 0.0, 0.0])
    edges = np.array([0.0, 0.1, np.nextafter(0.1, 1), tree.total, np.nextafter(tree.total, 0), 10.0])
    picked = tree.find_prefix(edges)
    assert set(picked.tolist()) <= {0, 2, 4}


def test_proportional_frequencies_chi_square() -> None:
    """n = 2e5 i.i.d. draws (find_prefix of U[0, total)); 19 dof, 0.1% critical value 43.82."""
    rng = np.random.default_rng(12345)
    values = rng.uniform(0.05, 2.0, size=20)
    tree = SumTree(20)
    tree.update(np.arange(20), values)
    n = 200_000
    picks = tree.find_prefix(rng.uniform(0, tree.total, size=n))
    counts = np.bincount(picks, minlength=20)
    assert chi_square(counts, values / values.sum()) < CHI_SQUARE_999[19]


def test_stratified_frequencies_chi_square() -> None:
    """Stratified batches of 256, 1e5+ draws in all; 29 dof, critical value 58.30.

    Stratified draws vary less than i.i.d. ones (the statistic sits well below the dof), so the
    i.i.d. test above is the sharp one; this checks that stratification does not bias the marginals.
    """
    rng = np.random.default_rng(777)
    values = rng.uniform(0.0, 1.0, size=30) ** 2 + 1e-3
    tree = SumTree(30)
    tree.update(np.arange(30), values)
    picks = np.concatenate([tree.sample_stratified(256, rng) for _ in range(400)])
    assert picks.size >= 100_000
    counts = np.bincount(picks, minlength=30)
    assert chi_square(counts, values / values.sum()) < CHI_SQUARE_999[29]
