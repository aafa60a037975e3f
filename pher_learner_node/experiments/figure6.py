"""The paper's Figure 6 from the committed grids: one panel per task, every mode's smoothed median
test success with its interquartile band, against env steps.

Each epoch's test success comes from 10 test episodes (steps of 0.1), so the panels show, per seed
``s`` and epoch ``e``, the trailing mean over the last ``W`` epochs,

    ȳ_s(e) = mean(y_s(e-W+1), ..., y_s(e))       (fewer at the start: e < W),

and then, per epoch, the median and the 25-75 % band over seeds of ``ȳ_s(e)``: the same windows
``scripts/milestones.py`` reads at its budgets. The x axis is the median over seeds of the env steps
by each epoch.

Each panel's title states what a reader needs to weigh it: the task, the budget reached by every
seed, the number of seeds, and the β schedule of its runs (read from each run's ``config.yaml``:
the paper's β0 = 0, or Schaul's β0 = 0.4, both annealed to 1), since the grids differ in it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from pher_learner_node.experiments.aggregate import Band, ResultsError, RunCurve, band, group_by_mode, trailing_mean
from pher_learner_node.experiments.figures import draw_band, mode_order, panel_grid
from pher_learner_node.experiments.report import RUNS, load_runs
from pher_learner_node.plotting import save_figure
from pher_learner_node.run_folder import CONFIG_NAME


def smoothed(curve: RunCurve, window: int) -> RunCurve:
    """``curve`` with ``test_success`` replaced by its trailing ``window``-epoch mean ȳ (module docstring)."""
    mean = trailing_mean(curve.test_success, window)  # test_success is finite (RunCurve checks it)
    return RunCurve(curve.mode, curve.seed, curve.epoch, curve.env_steps, np.clip(mean, 0.0, 1.0), curve.wall_s)


def beta_schedule(results_dir: Path, curves: Sequence[RunCurve]) -> str:
    """``"β0 = 0 → 1"``-style text from the runs' ``config.yaml`` (all runs must agree)."""
    values = set()
    for curve in curves:
        path = results_dir / RUNS / curve.mode / f"seed{curve.seed}" / CONFIG_NAME
        try:
            config = yaml.safe_load(path.read_text())
            values.add(float(config["replay"]["beta0"]))
        except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as error:
            raise ResultsError(f"{path}: cannot read replay.beta0 ({type(error).__name__}: {error})") from None
    if len(values) != 1:
        raise ResultsError(f"{results_dir}: runs differ in replay.beta0 {sorted(values)}")
    beta0 = values.pop()
    source = {0.0: " (paper)", 0.4: " (Schaul)"}.get(beta0, "")
    return f"β0 = {beta0:g} → 1{source}"


@dataclass(frozen=True)
class TaskPanel:
    """One task's panel: its title parts and a band per mode (uniform, per, pher, pher_weighted, then
    the weighting variants: the order of ``figures.MODE_COLOURS``)."""

    task: str
    env_steps: float
    """The budget every seed of every mode reached (the panel's x range)."""
    seeds: int
    beta: str
    bands: list[Band]

    @property
    def title(self) -> str:
        seeds = "1 seed" if self.seeds == 1 else f"{self.seeds} seeds"
        return f"{self.task}: {self.env_steps / 1e3:,.0f}k env steps, {seeds}, {self.beta}"


def task_panel(
    results_dir: Path, window: int, modes: Sequence[str] | None = None, task: str | None = None
) -> TaskPanel:
    """The panel of one committed grid (``results_dir`` as compare.py writes it)."""
    curves = load_runs(results_dir, modes)
    groups = group_by_mode(curves)
    if not groups:
        raise ResultsError(f"{results_dir}: no runs with a finished epoch")
    every = [curve for group in groups.values() for curve in group]
    shortest = min(len(curve) for curve in every)
    common = [curve.truncated(shortest) for curve in every]
    order = mode_order(groups)
    bands = [band([smoothed(c, window) for c in common if c.mode == mode]) for mode in order]
    seeds = {len(group) for group in groups.values()}
    return TaskPanel(
        task=task or results_dir.name,
        env_steps=float(min(curve.env_steps[-1] for curve in common)),
        seeds=min(seeds),
        beta=beta_schedule(results_dir, every),
        bands=bands,
    )


def plot_figure6(panels: Sequence[TaskPanel], out_png: str | Path, window: int, title: str = "") -> Path:
    """One panel per task, side by side (two per row beyond two tasks); returns the PNG's path."""
    if not panels:
        raise ResultsError("no task to plot")
    figure, axes = panel_grid(len(panels), 4.2)
    for axis, panel in zip(axes, panels, strict=True):
        for item in panel.bands:
            draw_band(axis, item.mode, item.seeds, item.env_steps, item.median, item.lower, item.upper)
        axis.set_title(panel.title, fontsize="medium")
        axis.set_xlabel("env steps")
        axis.set_ylabel(f"test success, {window}-epoch mean (median, 25-75 %)")
        axis.set_ylim(-0.02, 1.02)
        axis.set_xlim(0, panel.env_steps)
        axis.ticklabel_format(axis="x", style="sci", scilimits=(3, 3))
        axis.grid(alpha=0.3)
        axis.legend(loc="upper left", fontsize="small")
    return save_figure(figure, out_png, title)
