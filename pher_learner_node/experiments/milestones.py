"""Reading a finished grid at fixed budgets: which mode is ahead at which env step, on how many seeds.

A single epoch's test success is the mean of ``test_episodes`` (10) episodes, so one epoch moves in
steps of 0.1 and one lucky episode changes it. Here each seed's success at a budget ``b`` is the
**window mean** over the ``w`` epochs that end at the first epoch with ``env_steps ≥ b``:

    ȳ_s(b) = (1/w) Σ_{e = e_b - w + 1}^{e_b} y_s(e),    e_b = min {e : x_s(e) ≥ b}

(fewer epochs where the run is shorter than ``w`` at that point), i.e. the mean of ``w × 10`` test
episodes. Per mode the table gives ``median_s ȳ_s(b) [q25, q75]``; per pair of modes, on how many
seeds ``A`` is above ``B`` at ``b`` (seeds paired by seed number: same seed, same initial networks
and env seeds, different replay).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from pher_learner_node.experiments.aggregate import ResultsError, RunCurve, first_crossing
from pher_learner_node.run_folder import read_progress


def window_mean(curve: RunCurve, budget: float, window: int) -> float:
    """``ȳ_s(b)`` of the module docstring; ResultsError where the run never reaches ``budget``."""
    if window < 1:
        raise ResultsError(f"window must be >= 1 epoch, got {window}")
    reached = np.flatnonzero(curve.env_steps >= budget)
    if not reached.size:
        raise ResultsError(f"run {curve.mode} seed {curve.seed} ends at {curve.env_steps[-1]:,.0f} env steps, "
                           f"before {budget:,.0f}")  # fmt: skip
    end = int(reached[0]) + 1
    return float(np.mean(curve.test_success[max(0, end - window) : end]))


def _cell(values: Sequence[float]) -> str:
    low, median, high = np.percentile(values, [25.0, 50.0, 75.0])
    return f"{median:.2f} [{low:.2f}, {high:.2f}]"


def milestone_table(curves: Mapping[str, Sequence[RunCurve]], budgets: Sequence[float], window: int) -> str:
    """Markdown: one row per mode, one column per budget, ``median [IQR]`` of the seeds' window means."""
    header = "| mode | seeds | " + " | ".join(f"{b / 1000:,.0f}k" for b in budgets) + " |"
    lines = [header, "|---|---|" + "---|" * len(budgets)]
    for mode, runs in curves.items():
        cells = [_cell([window_mean(run, b, window) for run in runs]) for b in budgets]
        lines.append(f"| {mode} | {len(runs)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def lead_table(curves: Mapping[str, Sequence[RunCurve]], budgets: Sequence[float], window: int) -> str:
    """Markdown: for every ordered pair (A, B), at each budget, ``a/b/t``: seeds where A's window mean
    is above B's / below / tied (seeds paired by number; only seeds both modes have)."""
    modes = list(curves)
    header = "| A vs B | " + " | ".join(f"{b / 1000:,.0f}k" for b in budgets) + " |"
    lines = [header, "|---|" + "---|" * len(budgets)]
    for index, first in enumerate(modes):
        for second in modes[index + 1 :]:
            by_seed_a = {run.seed: run for run in curves[first]}
            by_seed_b = {run.seed: run for run in curves[second]}
            seeds = sorted(set(by_seed_a) & set(by_seed_b))
            cells = []
            for budget in budgets:
                diffs = [window_mean(by_seed_a[s], budget, window) - window_mean(by_seed_b[s], budget, window)
                         for s in seeds]  # fmt: skip
                above = sum(d > 1e-9 for d in diffs)
                below = sum(d < -1e-9 for d in diffs)
                cells.append(f"{above}/{below}/{len(diffs) - above - below}")
            lines.append(f"| {first} vs {second} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def crossings_table(curves: Mapping[str, Sequence[RunCurve]], thresholds: Sequence[float]) -> str:
    """Markdown: env steps at which each seed's (single-epoch) test success first reaches each threshold."""
    lines = ["| mode | " + " | ".join(f"steps to {t:g}, per seed" for t in thresholds) + " |",
             "|---|" + "---|" * len(thresholds)]  # fmt: skip
    for mode, runs in curves.items():
        cells = []
        for threshold in thresholds:
            steps = [
                first_crossing(run.env_steps, run.test_success, threshold) for run in sorted(runs, key=lambda r: r.seed)
            ]
            cells.append(", ".join("never" if not np.isfinite(x) else f"{x / 1000:,.0f}k" for x in steps))
        lines.append(f"| {mode} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def final_statistics(
    run_csv: Path, window: int, columns: Sequence[str] = ("mean_q", "mean_abs_td", "critic_loss")
) -> dict[str, float]:
    """Mean of ``columns`` over the last ``window`` rows of a progress.csv (the learner's Q / TD stats)."""
    _, rows = read_progress(run_csv)
    if not rows:
        raise ResultsError(f"{run_csv} has no rows")
    missing = [name for name in columns if name not in rows[0]]
    if missing:
        raise ResultsError(f"{run_csv} lacks columns {missing}")
    tail = rows[-window:]
    return {name: float(np.mean([float(row[name]) for row in tail])) for name in columns}
