"""learner_stats: bands over seeds from real results folders, clear errors, and the PNG (matplotlib, real files)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pher_learner_node.experiments.aggregate import ResultsError
from pher_learner_node.experiments.learner_stats import (
    Statistic,
    plot_learner_stats,
    read_series,
    runs_root,
    stat_bands,
)

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
COLUMNS = ("epoch", "env_steps", "test_success", "mean_q", "mean_abs_td", "critic_loss")


def write_stats(results: Path, mode: str, seed: int, mean_q: list[float], mean_abs_td: list[float]) -> Path:
    folder = results / "runs" / mode / f"seed{seed}"
    folder.mkdir(parents=True)
    rows = [
        ",".join(map(str, (e, e * 1000, 0.0, q, td, td * td)))
        for e, (q, td) in enumerate(zip(mean_q, mean_abs_td, strict=True), start=1)
    ]
    path = folder / "progress.csv"
    path.write_text(",".join(COLUMNS) + "\n" + "\n".join(rows) + "\n")
    return path


def test_bands_are_median_and_quartiles_over_seeds_cut_to_the_shortest_run(tmp_path: Path) -> None:
    write_stats(tmp_path, "uniform", 0, [-1.0, -2.0, -3.0], [0.1, 0.2, 0.3])
    write_stats(tmp_path, "uniform", 1, [-3.0, -4.0, -5.0, -9.0], [0.3, 0.4, 0.5, 0.9])  # one epoch more: cut
    write_stats(tmp_path, "uniform", 2, [-2.0, -3.0, -4.0], [0.2, 0.3, 0.4])
    write_stats(tmp_path, "pher", 0, [-1.0, -1.0, -1.0], [0.5, 0.5, 0.5])
    (tmp_path / "runs" / "pher" / "notes").mkdir()  # not a seed folder: ignored
    bands = stat_bands(tmp_path / "runs", Statistic.MEAN_Q, window=1)
    assert [b.mode for b in bands] == ["uniform", "pher"]  # the figures' mode order, not alphabetical
    uniform = bands[0]
    assert uniform.seeds == 3
    np.testing.assert_allclose(uniform.median, [-2.0, -3.0, -4.0])
    np.testing.assert_allclose(uniform.lower, [-2.5, -3.5, -4.5])  # numpy's linear quartiles of 3 values
    np.testing.assert_allclose(uniform.upper, [-1.5, -2.5, -3.5])
    np.testing.assert_allclose(uniform.env_steps, [1000, 2000, 3000])
    smoothed = stat_bands(tmp_path / "runs", Statistic.MEAN_ABS_TD, window=2, modes=["uniform"])
    assert [b.mode for b in smoothed] == ["uniform"]
    np.testing.assert_allclose(smoothed[0].median, [0.2, 0.25, 0.35])


def test_missing_columns_and_folders_are_clear_errors(tmp_path: Path) -> None:
    path = write_stats(tmp_path, "pher", 0, [-1.0], [0.1])
    with pytest.raises(ResultsError, match="lacks column 'actor_loss'"):
        read_series(path, "pher", 0, Statistic.ACTOR_LOSS)
    path.write_text(",".join(COLUMNS) + "\n1,1000,0.0,abc,0.1,0.01\n")
    with pytest.raises(ResultsError, match="non-numeric"):
        read_series(path, "pher", 0, Statistic.MEAN_Q)
    with pytest.raises(ResultsError, match="nothing to plot"):
        stat_bands(tmp_path / "empty" / "runs", Statistic.MEAN_Q, 5)


def test_the_figure_is_a_png_with_one_panel_per_statistic(tmp_path: Path) -> None:
    write_stats(tmp_path, "uniform", 0, [-1.0, -2.0], [0.1, 0.2])
    write_stats(tmp_path, "pher", 0, [-1.5, -2.5], [0.2, 0.3])
    out = plot_learner_stats(
        tmp_path / "runs", tmp_path / "stats.png", 2, [Statistic.MEAN_Q, Statistic.CRITIC_LOSS, Statistic.TEST_SUCCESS]
    )
    assert out.read_bytes().startswith(PNG_SIGNATURE)
    with pytest.raises(ResultsError, match="no statistic"):
        plot_learner_stats(tmp_path / "runs", tmp_path / "none.png", 2, [])


def test_runs_root_is_a_results_folders_runs_or_a_grid_folder(tmp_path: Path) -> None:
    assert runs_root(results_dir=tmp_path) == tmp_path / "runs"
    assert runs_root(grid_dir=tmp_path / "grid") == tmp_path / "grid"
    for both_or_none in ({}, {"results_dir": tmp_path, "grid_dir": tmp_path}):
        with pytest.raises(ResultsError, match="not both"):
            runs_root(**both_or_none)
