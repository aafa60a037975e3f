"""Aggregate test-success curves of several seeds: median and interquartile band, env steps to a
success threshold, normalized area under the curve, and a summary table per replay mode.

Conventions (all per replay mode, over its seeds ``s = 1..S``):

* **Common length.** Seeds are compared over the epochs that all of them finished:
  ``E = min_s len(curve_s)``; every statistic below uses epochs ``1..E`` only, so a half-finished
  seed never biases a band or a table row.
* **Band.** At each epoch ``e <= E``: ``median_s y_s(e)`` and the interquartile range
  ``[q25_s y_s(e), q75_s y_s(e)]``, with numpy's default (linear) percentile interpolation. With 5
  seeds, q25 and q75 are the 2nd and 4th smallest values. The x value at epoch e is
  ``median_s x_s(e)`` (identical across seeds for one config).
* **Steps to threshold τ.** Per seed: ``min {x_s(e) : y_s(e) >= τ}``, or +inf if never reached
  within the common length. The table reports the median over seeds (+inf, printed "—", as soon
  as the middle seeds never reach τ) and how many seeds reached τ.
* **Final success.** ``y_s(E)``; median and interquartile range over seeds.
* **Normalized AUC.** Per seed, the trapezoid area under ``y_s`` against env steps over the recorded
  points, divided by the span: ``AUC_s = (1 / (x(E) - x(1))) Σ_e (x(e+1) - x(e)) (y(e) + y(e+1)) / 2``,
  in [0, 1]; 1 means success 1 from the first evaluation on. With a single point it is ``y_s(1)``.
  The table reports the median over seeds.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from pher_learner_node.run_folder import REQUIRED_COLUMNS, read_progress

FloatArray = npt.NDArray[np.float64]
DEFAULT_THRESHOLDS = (0.5, 0.9)
NEVER = "—"


class ResultsError(ValueError):
    """A progress CSV or a set of curves cannot be aggregated; the message names the file or run."""


@dataclass(frozen=True)
class RunCurve:
    """One run's test success per epoch (the rows of its ``progress.csv``)."""

    mode: str
    """Replay mode value, e.g. ``"pher"``."""
    seed: int
    """The run's seed."""
    epoch: FloatArray
    """Epoch numbers 1..E."""
    env_steps: FloatArray
    """Env steps collected by the end of each epoch (non-decreasing)."""
    test_success: FloatArray
    """Mean final ``is_success`` of the deterministic test episodes, in [0, 1]."""
    wall_s: FloatArray | None = None
    """Training wall-clock seconds by the end of each epoch, when the CSV has them."""

    def __post_init__(self) -> None:
        lengths = {len(self.epoch), len(self.env_steps), len(self.test_success)}
        if self.wall_s is not None:
            lengths.add(len(self.wall_s))
        where = f"run {self.mode} seed {self.seed}"
        if len(lengths) != 1:
            raise ResultsError(f"{where}: columns have different lengths {sorted(lengths)}")
        if not np.all(np.isfinite(self.test_success)):
            raise ResultsError(f"{where}: test_success has NaN/inf (was the run made with test_episodes 0?)")
        if np.any((self.test_success < 0.0) | (self.test_success > 1.0)):
            raise ResultsError(f"{where}: test_success outside [0, 1]")
        if np.any(np.diff(self.env_steps) < 0):
            raise ResultsError(f"{where}: env_steps decrease")

    def __len__(self) -> int:
        return len(self.epoch)

    def truncated(self, epochs: int) -> RunCurve:
        """The first ``epochs`` rows."""
        wall = None if self.wall_s is None else self.wall_s[:epochs]
        return RunCurve(self.mode, self.seed, self.epoch[:epochs], self.env_steps[:epochs],
                        self.test_success[:epochs], wall)  # fmt: skip


def read_run_csv(path: str | Path, mode: str, seed: int) -> RunCurve:
    """Read a run folder's ``progress.csv``, train_local's or the stack's (needs epoch, env_steps, test_success;
    uses wall_s)."""
    source = Path(path)
    try:
        columns, rows = read_progress(source)
    except OSError as error:
        raise ResultsError(f"cannot read {source}: {error}") from error
    missing = [name for name in REQUIRED_COLUMNS if name not in columns]
    if missing:
        raise ResultsError(f"{source} lacks columns {missing} (has {columns})")

    def column(name: str) -> FloatArray:
        try:
            return np.array([float(row[name]) for row in rows], dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise ResultsError(f"{source}: column {name!r} has a non-numeric value: {error}") from error

    wall = column("wall_s") if "wall_s" in columns else None
    try:
        return RunCurve(mode, seed, column("epoch"), column("env_steps"), column("test_success"), wall)
    except ResultsError as error:
        raise ResultsError(f"{source}: {error}") from error


@dataclass(frozen=True)
class Band:
    """Median and interquartile band of one mode's seeds over their common epochs."""

    mode: str
    seeds: int
    epoch: FloatArray
    env_steps: FloatArray
    median: FloatArray
    lower: FloatArray
    """25th percentile."""
    upper: FloatArray
    """75th percentile."""


def trailing_mean(values: FloatArray, window: int) -> FloatArray:
    """``mean(v[e-W+1..e])`` per epoch ``e`` (fewer at the start); NaN epochs (no update yet) are skipped."""
    if window < 1:
        raise ResultsError(f"window must be >= 1 epoch, got {window}")
    finite = np.isfinite(values)
    sums = np.concatenate(([0.0], np.cumsum(np.where(finite, values, 0.0))))
    counts = np.concatenate(([0], np.cumsum(finite)))
    ends = np.arange(1, len(values) + 1)
    starts = np.maximum(0, ends - window)
    count = counts[ends] - counts[starts]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, (sums[ends] - sums[starts]) / np.maximum(count, 1), np.nan)


def common_length(curves: Sequence[RunCurve]) -> int:
    """``min`` over the curves of their number of epochs (0 for no curves)."""
    return min((len(curve) for curve in curves), default=0)


def _stack(curves: Sequence[RunCurve], where: str) -> tuple[list[RunCurve], int]:
    if not curves:
        raise ResultsError(f"{where}: no runs")
    length = common_length(curves)
    if length == 0:
        raise ResultsError(f"{where}: a run has no finished epoch yet")
    return [curve.truncated(length) for curve in curves], length


def band(curves: Sequence[RunCurve]) -> Band:
    """Median and interquartile band at each common epoch (see the module docstring)."""
    mode = curves[0].mode if curves else "?"
    truncated, _ = _stack(curves, f"band of mode {mode}")
    success = np.stack([curve.test_success for curve in truncated])
    steps = np.stack([curve.env_steps for curve in truncated])
    lower, median, upper = np.percentile(success, [25.0, 50.0, 75.0], axis=0)
    return Band(mode, len(truncated), truncated[0].epoch.copy(), np.median(steps, axis=0), median, lower, upper)


def first_crossing(x: FloatArray, success: FloatArray, threshold: float) -> float:
    """``min {x[e] : success[e] >= threshold}``, or +inf if never."""
    hits = np.flatnonzero(success >= threshold)
    return float(x[hits[0]]) if hits.size else math.inf


def normalized_auc(env_steps: FloatArray, success: FloatArray) -> float:
    """Trapezoid area under success(env_steps) divided by the env-step span (see module doc)."""
    if len(success) == 0:
        raise ResultsError("normalized_auc of an empty curve")
    if len(success) == 1:
        return float(success[0])
    span = float(env_steps[-1] - env_steps[0])
    if span <= 0:
        raise ResultsError(f"normalized_auc: env steps span {span} must be > 0")
    widths = np.diff(env_steps)
    area = float(np.sum(widths * (success[1:] + success[:-1]) / 2.0))
    return area / span


@dataclass(frozen=True)
class ThresholdResult:
    """Env steps (and wall seconds) to a success threshold, median over seeds."""

    threshold: float
    median_env_steps: float
    """+inf when the median seed never reaches it."""
    reached: int
    """Seeds that reached the threshold."""
    median_wall_s: float
    """Median training wall-clock seconds to the threshold (+inf as above, NaN if no wall_s)."""


@dataclass(frozen=True)
class ModeSummary:
    """One row of the comparison table."""

    mode: str
    seeds: int
    epochs: int
    env_steps: float
    """Env steps of the common budget (median last x)."""
    thresholds: tuple[ThresholdResult, ...]
    final_median: float
    final_lower: float
    final_upper: float
    auc_median: float


def summarize(curves: Sequence[RunCurve], thresholds: Iterable[float] = DEFAULT_THRESHOLDS) -> ModeSummary:
    """Table row for one mode's seeds (see the module docstring for every statistic)."""
    mode = curves[0].mode if curves else "?"
    truncated, length = _stack(curves, f"summary of mode {mode}")
    results = []
    for threshold in thresholds:
        steps = [first_crossing(c.env_steps, c.test_success, threshold) for c in truncated]
        if all(c.wall_s is not None for c in truncated):
            walls = [first_crossing(c.wall_s, c.test_success, threshold) for c in truncated]  # type: ignore[arg-type]
            wall = float(np.median(walls))
        else:
            wall = math.nan
        reached = sum(math.isfinite(value) for value in steps)
        results.append(ThresholdResult(threshold, float(np.median(steps)), reached, wall))
    final = np.array([c.test_success[-1] for c in truncated])
    lower, median, upper = np.percentile(final, [25.0, 50.0, 75.0])
    auc = float(np.median([normalized_auc(c.env_steps, c.test_success) for c in truncated]))
    budget = float(np.median([c.env_steps[-1] for c in truncated]))
    return ModeSummary(mode, len(truncated), length, budget, tuple(results), float(median), float(lower),
                       float(upper), auc)  # fmt: skip


def group_by_mode(curves: Iterable[RunCurve]) -> dict[str, list[RunCurve]]:
    """Curves grouped by mode, each group sorted by seed, in first-seen mode order."""
    groups: dict[str, list[RunCurve]] = {}
    for curve in curves:
        groups.setdefault(curve.mode, []).append(curve)
    return {mode: sorted(group, key=lambda c: c.seed) for mode, group in groups.items()}


def _steps(value: float) -> str:
    return f"{value:,.0f}" if math.isfinite(value) else NEVER


def _seconds(value: float) -> str:
    return f"{value:,.0f}" if math.isfinite(value) else NEVER


def format_table(summaries: Sequence[ModeSummary], markdown: bool = True) -> str:
    """A markdown table, one row per mode."""
    if not summaries:
        return "(no runs)\n"
    thresholds = [result.threshold for result in summaries[0].thresholds]
    header = ["mode", "seeds", "epochs", "env steps"]
    for threshold in thresholds:
        header += [f"steps to {threshold:g} (reached)", f"wall s to {threshold:g}"]
    header += ["final success median [IQR]", "AUC (norm.)"]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for summary in summaries:
        cells = [summary.mode, str(summary.seeds), str(summary.epochs), f"{summary.env_steps:,.0f}"]
        for result in summary.thresholds:
            cells += [f"{_steps(result.median_env_steps)} ({result.reached}/{summary.seeds})",
                      _seconds(result.median_wall_s)]  # fmt: skip
        cells += [f"{summary.final_median:.2f} [{summary.final_lower:.2f}, {summary.final_upper:.2f}]",
                  f"{summary.auc_median:.3f}"]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    text = "\n".join(lines) + "\n"
    return text if markdown else text.replace("|", " ")


def summaries_by_mode(
    groups: Mapping[str, Sequence[RunCurve]], thresholds: Iterable[float] = DEFAULT_THRESHOLDS
) -> list[ModeSummary]:
    """:func:`summarize` per mode, in the mapping's order."""
    levels = tuple(thresholds)
    return [summarize(curves, levels) for curves in groups.values() if curves]
