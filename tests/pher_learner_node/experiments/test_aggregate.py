"""Exact values of the comparison statistics: median / interquartile band, env steps to a
threshold, normalized AUC, the summary row and its table, and CSV validation."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pher_learner_node.experiments.aggregate import (
    NEVER,
    ResultsError,
    RunCurve,
    band,
    first_crossing,
    format_table,
    group_by_mode,
    normalized_auc,
    read_run_csv,
    summarize,
    trailing_mean,
)


def curve(success: list[float], seed: int = 0, mode: str = "pher", steps_per_epoch: float = 1000.0,
          wall_per_epoch: float | None = 10.0) -> RunCurve:  # fmt: skip
    n = len(success)
    epoch = np.arange(1, n + 1, dtype=np.float64)
    wall = None if wall_per_epoch is None else epoch * wall_per_epoch
    return RunCurve(mode, seed, epoch, epoch * steps_per_epoch, np.array(success, dtype=np.float64), wall)


def test_band_five_seeds_is_median_and_second_and_fourth_values() -> None:
    values = [0.6, 0.0, 1.0, 0.2, 0.4]  # sorted: 0, 0.2, 0.4, 0.6, 1.0
    result = band([curve([v, 1.0], seed=i) for i, v in enumerate(values)])
    assert result.seeds == 5
    assert result.median[0] == pytest.approx(0.4)
    assert result.lower[0] == pytest.approx(0.2)
    assert result.upper[0] == pytest.approx(0.6)
    np.testing.assert_allclose(result.env_steps, [1000.0, 2000.0])
    np.testing.assert_allclose(result.epoch, [1.0, 2.0])
    assert result.median[1] == result.lower[1] == result.upper[1] == 1.0


def test_band_four_seeds_interpolates_linearly() -> None:
    # sorted 0, 0.2, 0.4, 1.0: q25 at rank 0.75 -> 0.15; median 0.3; q75 at rank 2.25 -> 0.55
    result = band([curve([v], seed=i) for i, v in enumerate([1.0, 0.2, 0.0, 0.4])])
    assert (result.lower[0], result.median[0], result.upper[0]) == pytest.approx((0.15, 0.3, 0.55))


def test_band_uses_only_epochs_all_seeds_finished() -> None:
    result = band([curve([0.1, 0.2, 0.3], seed=0), curve([0.3, 0.4], seed=1)])
    assert len(result.median) == 2
    np.testing.assert_allclose(result.median, [0.2, 0.3])


def test_band_rejects_empty_input() -> None:
    with pytest.raises(ResultsError, match="no runs"):
        band([])
    with pytest.raises(ResultsError, match="no finished epoch"):
        band([curve([])])


def test_first_crossing() -> None:
    x = np.array([1000.0, 2000.0, 3000.0])
    y = np.array([0.1, 0.5, 0.95])
    assert first_crossing(x, y, 0.5) == 2000.0  # >= counts
    assert first_crossing(x, y, 0.9) == 3000.0
    assert first_crossing(x, y, 0.99) == math.inf


def test_normalized_auc_exact() -> None:
    x = np.array([1000.0, 2000.0, 3000.0])
    # trapezoids: 1000*(0+0.5)/2 + 1000*(0.5+1)/2 = 250 + 750 = 1000; span 2000
    assert normalized_auc(x, np.array([0.0, 0.5, 1.0])) == pytest.approx(0.5)
    assert normalized_auc(x, np.ones(3)) == pytest.approx(1.0)
    assert normalized_auc(x[:1], np.array([0.7])) == pytest.approx(0.7)
    # uneven spacing: widths 1000, 3000 -> (1000*0.5 + 3000*1.0) / 4000
    assert normalized_auc(np.array([0.0, 1000.0, 4000.0]), np.array([0.0, 1.0, 1.0])) == pytest.approx(3500 / 4000)


def test_summary_steps_to_threshold_median_over_seeds() -> None:
    runs = [
        curve([0.5, 0.9, 1.0], seed=0),  # 0.5 at 1000, 0.9 at 2000
        curve([0.0, 0.6, 0.8], seed=1),  # 0.5 at 2000, 0.9 never
        curve([0.0, 0.0, 0.9], seed=2),  # 0.5 at 3000, 0.9 at 3000
    ]
    summary = summarize(runs, (0.5, 0.9))
    half, high = summary.thresholds
    assert (half.median_env_steps, half.reached) == (2000.0, 3)
    assert half.median_wall_s == pytest.approx(20.0)
    assert (high.median_env_steps, high.reached) == (3000.0, 2)  # median of 2000, inf, 3000
    assert summary.final_median == pytest.approx(0.9)
    assert (summary.final_lower, summary.final_upper) == pytest.approx((0.85, 0.95))
    assert summary.epochs == 3 and summary.seeds == 3 and summary.env_steps == 3000.0
    aucs = [(0.5 + 0.9) / 4 + (0.9 + 1.0) / 4, (0.0 + 0.6) / 4 + (0.6 + 0.8) / 4, 0.9 / 4]
    assert summary.auc_median == pytest.approx(float(np.median(aucs)))


def test_summary_never_when_most_seeds_fail_and_table_prints_dash() -> None:
    runs = [curve([0.0, 0.95], seed=0), curve([0.0, 0.1], seed=1), curve([0.0, 0.2], seed=2)]
    summary = summarize(runs, (0.9,))
    assert summary.thresholds[0].median_env_steps == math.inf
    assert summary.thresholds[0].reached == 1
    table = format_table([summary])
    row = table.splitlines()[2]
    assert f"{NEVER} (1/3)" in row
    assert row.startswith("| pher | 3 | 2 | 2,000 |")


def test_summary_without_wall_clock_is_nan() -> None:
    summary = summarize([curve([1.0], wall_per_epoch=None)], (0.5,))
    assert math.isnan(summary.thresholds[0].median_wall_s)
    assert summary.thresholds[0].median_env_steps == 1000.0


def test_group_by_mode_sorts_seeds_and_keeps_mode_order() -> None:
    groups = group_by_mode([curve([0.1], 2, "uniform"), curve([0.1], 1, "pher"), curve([0.1], 0, "uniform")])
    assert list(groups) == ["uniform", "pher"]
    assert [c.seed for c in groups["uniform"]] == [0, 2]


def test_read_run_csv_reads_train_local_columns(tmp_path: Path) -> None:
    path = tmp_path / "progress.csv"
    path.write_text("epoch,env_steps,updates,test_success,wall_s\n1,500,10,0.25,1.5\n2,1000,20,0.75,3.0\n")
    result = read_run_csv(path, "uniform", 3)
    np.testing.assert_allclose(result.test_success, [0.25, 0.75])
    np.testing.assert_allclose(result.env_steps, [500, 1000])
    assert result.wall_s is not None and result.wall_s[-1] == 3.0
    assert (result.mode, result.seed) == ("uniform", 3)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("epoch,env_steps\n1,500\n", "lacks columns \\['test_success'\\]"),
        ("epoch,env_steps,test_success\n1,500,nan\n", "NaN"),
        ("epoch,env_steps,test_success\n1,500,1.5\n", "outside"),
        ("epoch,env_steps,test_success\n1,500,0.1\n2,400,0.2\n", "decrease"),
        ("epoch,env_steps,test_success\n1,x,0.1\n", "non-numeric"),
    ],
)
def test_read_run_csv_rejects_bad_files(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "progress.csv"
    path.write_text(text)
    with pytest.raises(ResultsError, match=message) as error:
        read_run_csv(path, "pher", 0)
    assert str(path) in str(error.value)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.lists(st.floats(0.0, 1.0), min_size=3, max_size=3), min_size=1, max_size=7))
def test_band_is_ordered_and_auc_bounded(rows: list[list[float]]) -> None:
    runs = [curve(values, seed=i) for i, values in enumerate(rows)]
    result = band(runs)
    assert np.all(result.lower <= result.median + 1e-12)
    assert np.all(result.median <= result.upper + 1e-12)
    for run in runs:
        auc = normalized_auc(run.env_steps, run.test_success)
        assert run.test_success.min() - 1e-12 <= auc <= run.test_success.max() + 1e-12


def test_trailing_mean_by_hand_skips_nan_epochs() -> None:
    np.testing.assert_allclose(trailing_mean(np.array([1.0, 2.0, 3.0, 5.0]), 2), [1.0, 1.5, 2.5, 4.0])
    # an epoch without updates (NaN) counts as missing, not as zero; a window of NaNs only stays NaN
    result = trailing_mean(np.array([math.nan, 2.0, math.nan, 4.0]), 2)
    assert math.isnan(result[0])
    np.testing.assert_allclose(result[1:], [2.0, 2.0, 4.0])
    with pytest.raises(ResultsError, match="window must be >= 1"):
        trailing_mean(np.ones(3), 0)
