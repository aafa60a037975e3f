"""The learner's own statistics of a committed grid, per mode, against env steps: Q, |δ| and the losses.

Where test success is all zeros (HandManipulateBlock at 1M of the published ~40M env steps) or where
modes part (FetchSlide), these say what the critic is doing. Each ``progress.csv`` row holds, for its
epoch, the mean over the epoch's cycles of each cycle's mean over its updates (``train_local``):

* ``mean_q``: mean of Q(s, a) over the update batches (rewards are 0 or -1 per step, so Q ∈ [-1/(1-γ), 0]);
* ``mean_abs_td``: mean |δ| = |y - Q(s, a)|, y = r + γ Q'(s', π'(s')); the quantity PER/PHER prioritise;
* ``critic_loss``: the IS-weighted mean of δ² (weights 1 for ``uniform``);
* ``actor_loss``: -mean Q(s, π(s)) (plus the action penalty).

A mode's batches differ in what they sample (prioritised real rows, hindsight rows, IS weights), so these
are statistics *of each mode's own batches*, not of one fixed state distribution: a lower mean |δ| under
PHER can mean it samples what it has already fitted. Per seed ``s`` and epoch ``e`` the panel shows the
trailing ``W``-epoch mean of the column, then per epoch the median and the 25-75 % band over seeds (the
smoothing of :mod:`pher_learner_node.experiments.figure6`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from pher_learner_node.experiments.aggregate import ResultsError, trailing_mean
from pher_learner_node.experiments.figures import draw_band, mode_order, panel_grid
from pher_learner_node.experiments.report import RUNS, SEED_FOLDER
from pher_learner_node.plotting import save_figure
from pher_learner_node.run_folder import PROGRESS_NAME, read_progress

FloatArray = NDArray[np.float64]


class Statistic(Enum):
    """A progress.csv column this figure can draw, with its axis label."""

    TEST_SUCCESS = "test_success"
    TRAIN_SUCCESS = "train_success"
    MEAN_Q = "mean_q"
    MEAN_ABS_TD = "mean_abs_td"
    CRITIC_LOSS = "critic_loss"
    ACTOR_LOSS = "actor_loss"

    @property
    def label(self) -> str:
        return {
            Statistic.TEST_SUCCESS: "test success",
            Statistic.TRAIN_SUCCESS: "train success (exploring)",
            Statistic.MEAN_Q: "mean Q(s, a) of the batches",
            Statistic.MEAN_ABS_TD: "mean |δ| of the batches",
            Statistic.CRITIC_LOSS: "critic loss (IS-weighted mean δ²)",
            Statistic.ACTOR_LOSS: "actor loss (-mean Q(s, π(s)))",
        }[self]


DEFAULT_STATISTICS = (Statistic.TEST_SUCCESS, Statistic.MEAN_Q, Statistic.MEAN_ABS_TD, Statistic.CRITIC_LOSS)


@dataclass(frozen=True)
class SeedSeries:
    """One run's env steps and one column, per epoch."""

    mode: str
    seed: int
    env_steps: FloatArray
    values: FloatArray


@dataclass(frozen=True)
class StatBand:
    """One mode's median and 25-75 % band of a smoothed column over its seeds, per common epoch."""

    mode: str
    seeds: int
    env_steps: FloatArray
    median: FloatArray
    lower: FloatArray
    upper: FloatArray


def read_series(path: Path, mode: str, seed: int, statistic: Statistic) -> SeedSeries:
    """One column of a ``progress.csv``; ResultsError for a missing column or a non-numeric value."""
    try:
        columns, rows = read_progress(path)
    except OSError as error:
        raise ResultsError(f"cannot read {path}: {error}") from error
    for name in ("env_steps", statistic.value):
        if name not in columns:
            raise ResultsError(f"{path} lacks column {name!r} (has {columns})")
    try:
        steps = np.array([float(row["env_steps"]) for row in rows])
        values = np.array([float(row[statistic.value]) for row in rows])
    except (TypeError, ValueError) as error:
        raise ResultsError(f"{path}: a non-numeric value: {error}") from error
    return SeedSeries(mode, seed, steps, values)


def runs_root(results_dir: Path | None = None, grid_dir: Path | None = None) -> Path:
    """The folder holding ``<mode>/seed<k>/progress.csv``: a results folder's ``runs/`` (committed
    grids) or a grid folder itself (runs still training, e.g. ``runs/figure6/<env>``)."""
    if results_dir is not None and grid_dir is None:
        return results_dir / RUNS
    if grid_dir is not None and results_dir is None:
        return grid_dir
    raise ResultsError("give a results folder or a grid folder, not both")


def grid_name(root: Path) -> str:
    """The name a figure gives the grid: the results folder's (``.../<name>/runs``) or the grid folder's."""
    return root.parent.name if root.name == RUNS else root.name


def stat_bands(root: Path, statistic: Statistic, window: int, modes: Sequence[str] | None = None) -> list[StatBand]:
    """Per mode (in ``figures.mode_order``), the band of ``statistic`` over the epochs every run of
    ``root`` (:func:`runs_root`) has."""
    if not root.is_dir():
        raise ResultsError(f"no {root} folder: nothing to plot")
    found = sorted(path.name for path in root.iterdir() if path.is_dir())
    chosen = [mode for mode in modes if mode in found] if modes is not None else found
    series = [
        read_series(run / PROGRESS_NAME, mode, int(match.group(1)), statistic)
        for mode in chosen
        for run in sorted((root / mode).iterdir())
        if (match := SEED_FOLDER.match(run.name)) and (run / PROGRESS_NAME).is_file()
    ]
    series = [item for item in series if len(item.values)]
    if not series:
        raise ResultsError(f"{root}: no run with a finished epoch")
    shortest = min(len(item.values) for item in series)
    order = mode_order(item.mode for item in series)
    bands = []
    for mode in order:
        runs = [item for item in series if item.mode == mode]
        smoothed = np.stack([trailing_mean(item.values[:shortest], window) for item in runs])
        steps = np.stack([item.env_steps[:shortest] for item in runs])
        with np.errstate(invalid="ignore"):
            lower, median, upper = np.nanpercentile(smoothed, [25.0, 50.0, 75.0], axis=0)
        bands.append(StatBand(mode, len(runs), np.median(steps, axis=0), median, lower, upper))
    return bands


def plot_learner_stats(
    root: Path,
    out_png: str | Path,
    window: int,
    statistics: Sequence[Statistic] = DEFAULT_STATISTICS,
    modes: Sequence[str] | None = None,
    title: str = "",
) -> Path:
    """One panel per statistic (two per row), every mode's band; returns the PNG's path."""
    if not statistics:
        raise ResultsError("no statistic to plot")
    figure, axes = panel_grid(len(statistics), 4.0)
    for axis, statistic in zip(axes, statistics, strict=True):
        for item in stat_bands(root, statistic, window, modes):
            draw_band(axis, item.mode, item.seeds, item.env_steps, item.median, item.lower, item.upper)
        axis.set_title(statistic.label, fontsize="medium")
        axis.set_xlabel("env steps")
        axis.ticklabel_format(axis="x", style="sci", scilimits=(3, 3))
        axis.grid(alpha=0.3)
        axis.legend(loc="best", fontsize="small")
    heading = title or f"{grid_name(root)}: learner statistics, {window}-epoch mean (median, 25-75 % over seeds)"
    return save_figure(figure, out_png, heading)
