"""The comparison figure in the paper's style (its Figure 6): median test success with an
interquartile band, one line per replay mode; left panel against env steps, right against epochs.
matplotlib with the Agg backend (no display)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from pher_learner_node.experiments.aggregate import Band, RunCurve
from pher_learner_node.plotting import save_figure

MODE_COLOURS = {
    "uniform": "tab:blue",
    "per": "tab:purple",
    "pher": "tab:red",
    "pher_weighted": "tab:green",
    "pher_weighted_per_tree": "tab:olive",
    "pher_weighted_hindsight_beta0": "tab:cyan",
    "pher_weighted_pairs": "tab:brown",
    "none": "tab:gray",
}


def mode_order(modes: Iterable[str]) -> list[str]:
    """``modes`` in the figures' order (that of :data:`MODE_COLOURS`), unknown ones after, alphabetically."""
    known = list(MODE_COLOURS)
    return sorted(set(modes), key=lambda mode: (known.index(mode) if mode in known else len(known), mode))


def panel_grid(count: int, height: float) -> tuple[Any, list[Any]]:
    """A figure of ``count`` panels, two per row (one row for one or two), the unused cell hidden."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    columns = min(2, count)
    rows = (count + columns - 1) // columns
    figure, axes = plt.subplots(rows, columns, figsize=(6.4 * columns, height * rows), squeeze=False)
    cells = list(axes.flat)
    for axis in cells[count:]:
        axis.set_visible(False)
    return figure, cells[:count]


def draw_band(axis: Any, mode: str, seeds: int, x: Any, median: Any, lower: Any, upper: Any) -> None:
    """One mode's median line and 25-75 % band in its colour, labelled with its number of seeds."""
    colour = MODE_COLOURS.get(mode)
    axis.plot(x, median, color=colour, label=f"{mode} (n={seeds})", linewidth=1.8)
    axis.fill_between(x, lower, upper, color=colour, alpha=0.18, linewidth=0)


def plot_bands(bands: Sequence[Band], out_png: str | Path, title: str) -> Path:
    """Write the two-panel PNG; returns its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    figure, (by_steps, by_epoch) = plt.subplots(1, 2, figsize=(12, 4.2), sharey=True)
    for item in bands:
        colour = MODE_COLOURS.get(item.mode)
        label = f"{item.mode} (n={item.seeds})"
        for axis, x in ((by_steps, item.env_steps), (by_epoch, item.epoch)):
            axis.plot(x, item.median, color=colour, label=label, linewidth=1.8)
            axis.fill_between(x, item.lower, item.upper, color=colour, alpha=0.2, linewidth=0)
    by_steps.set_xlabel("env steps")
    by_epoch.set_xlabel("epoch")
    by_steps.set_ylabel("median test success (band: 25-75%)")
    for axis in (by_steps, by_epoch):
        axis.set_ylim(-0.02, 1.02)
        axis.set_xlim(left=0)
        axis.grid(alpha=0.3)
    by_steps.ticklabel_format(axis="x", style="sci", scilimits=(3, 3))
    by_epoch.xaxis.set_major_locator(MaxNLocator(integer=True))
    if bands:
        by_epoch.legend(loc="best", fontsize="small")
    return save_figure(figure, out_png, title)


def plot_search(curves: Mapping[str, Sequence[RunCurve]], out_png: str | Path, title: str, target: float) -> Path:
    """Config search figure: test success of every run against env steps (left) and training
    wall-clock minutes (right), one colour per config, one line per seed; the target as a dashed
    line. Runs end where they first reached the target."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (by_steps, by_wall) = plt.subplots(1, 2, figsize=(12, 4.4), sharey=True)
    colours = plt.get_cmap("tab10")
    styles = ("-", "--", ":", "-.")
    for index, (name, runs) in enumerate(curves.items()):
        for number, run in enumerate(sorted(runs, key=lambda r: r.seed)):
            label = name if number == 0 else None
            style = dict(color=colours(index % 10), linestyle=styles[number % len(styles)], linewidth=1.6)
            by_steps.plot(run.env_steps, run.test_success, label=label, **style)
            if run.wall_s is not None:
                by_wall.plot(run.wall_s / 60.0, run.test_success, **style)
    for axis in (by_steps, by_wall):
        axis.axhline(target, color="black", linewidth=0.8, linestyle="--")
        axis.set_ylim(-0.02, 1.02)
        axis.set_xlim(left=0)
        axis.grid(alpha=0.3)
    by_steps.set_xlabel("env steps")
    by_wall.set_xlabel("training wall-clock (min)")
    by_steps.set_ylabel("test success (line style: seed)")
    by_steps.ticklabel_format(axis="x", style="sci", scilimits=(3, 3))
    by_steps.legend(loc="best", fontsize="small")
    return save_figure(figure, out_png, title)
