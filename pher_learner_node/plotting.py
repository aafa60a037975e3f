"""Plots of test success against epoch and env steps (matplotlib, Agg backend, no display).

``plot_success([run_a/progress.csv, run_b/progress.csv], "success.png", "FetchPush-v4")`` draws
one line per run in two panels. Runs can also be given as :class:`Curve` objects (e.g. built by
the ROS run_stack from its own records).
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class Curve:
    """One run's test-success curve."""

    label: str
    epoch: Sequence[float]
    env_steps: Sequence[float]
    test_success: Sequence[float]


def read_curve(csv_path: str | Path, label: str | None = None) -> Curve:
    """A Curve from a progress CSV with columns epoch, env_steps, test_success (label: folder name)."""
    path = Path(csv_path)
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    missing = {"epoch", "env_steps", "test_success"} - set(rows[0] if rows else {})
    if rows and missing:
        raise ValueError(f"{path} lacks columns {sorted(missing)}")
    return Curve(
        label=label or path.parent.name or path.stem,
        epoch=[float(r["epoch"]) for r in rows],
        env_steps=[float(r["env_steps"]) for r in rows],
        test_success=[float(r["test_success"]) for r in rows],
    )


def plot_success(runs: Sequence[str | Path | Curve], out_png: str | Path, title: str = "") -> Path:
    """Two panels (success vs epoch, success vs env steps), one line per run; returns the PNG path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = [run if isinstance(run, Curve) else read_curve(run) for run in runs]
    figure, (by_epoch, by_steps) = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for curve in curves:
        by_epoch.plot(curve.epoch, curve.test_success, marker=".", label=curve.label)
        by_steps.plot(curve.env_steps, curve.test_success, marker=".", label=curve.label)
    by_epoch.set_xlabel("epoch")
    by_steps.set_xlabel("env steps")
    by_epoch.set_ylabel("test success")
    for axis in (by_epoch, by_steps):
        axis.set_ylim(-0.02, 1.02)
        axis.grid(alpha=0.3)
    if curves:
        by_steps.legend(loc="lower right", fontsize="small")
    return save_figure(figure, out_png, title)


def save_figure(figure: Any, out_png: str | Path, title: str) -> Path:
    """Title, lay out and write ``figure`` to ``out_png`` (parent folders created), then close it."""
    import matplotlib.pyplot as plt

    figure.suptitle(title)
    figure.tight_layout()
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=100)
    plt.close(figure)
    return out
