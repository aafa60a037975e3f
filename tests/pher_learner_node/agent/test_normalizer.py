"""Running mean/std normalizer."""

from __future__ import annotations

import numpy as np
import pytest

from pher_learner_node.agent.normalizer import Normalizer


def test_matches_numpy_statistics_over_several_updates() -> None:
    rng = np.random.default_rng(0)
    chunks = [rng.normal(3.0, 2.0, size=(n, 4)) for n in (10, 1, 57)]
    normalizer = Normalizer(4, eps=0.01, clip=5.0)
    for chunk in chunks:
        normalizer.update(chunk)
    data = np.concatenate(chunks)
    np.testing.assert_allclose(normalizer.mean, data.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(normalizer.std, data.std(axis=0), rtol=1e-9)
    assert normalizer.count == 68 and normalizer.sum.dtype == np.float64


def test_eps_floor_and_clip() -> None:
    normalizer = Normalizer(2, eps=0.01, clip=5.0)
    normalizer.update(np.array([[1.0, 0.0], [1.0, 2.0]]))
    np.testing.assert_allclose(normalizer.std, [0.01, 1.0])
    out = normalizer.normalize(np.array([[1.5, 100.0], [1.0, 1.5]]))
    np.testing.assert_allclose(out, [[5.0, 5.0], [0.0, 0.5]])
    assert out.dtype == np.float32


def test_identity_before_updates_and_state_round_trip() -> None:
    normalizer = Normalizer(3)
    np.testing.assert_allclose(normalizer.normalize(np.array([[1.0, -2.0, 9.0]])), [[1.0, -2.0, 5.0]])
    normalizer.update(np.arange(12.0).reshape(4, 3))
    copy = Normalizer(3)
    copy.load_state_dict(normalizer.state_dict())
    assert copy.mean.tobytes() == normalizer.mean.tobytes() and copy.count == 4
    with pytest.raises(ValueError, match="NaN"):
        normalizer.update(np.array([[np.nan, 0.0, 0.0]]))
