"""Committed results of a grid: copy each run's CSV and config out of the grid folder, read them
back, and write the figure and the table.

Layout of a results folder (what goes into git; checkpoints stay in the grid folder)::

    RESULTS_DIR/runs/<mode>/seed<k>/progress.csv
    RESULTS_DIR/runs/<mode>/seed<k>/config.yaml
    RESULTS_DIR/<env_id>.png        median + interquartile band per mode
    RESULTS_DIR/table.md            the summary table (see aggregate.format_table)
"""

from __future__ import annotations

import re
import shutil
from collections.abc import Iterable, Sequence
from pathlib import Path

from pher_learner_node.experiments.aggregate import (
    DEFAULT_THRESHOLDS,
    ResultsError,
    RunCurve,
    band,
    format_table,
    group_by_mode,
    read_run_csv,
    summaries_by_mode,
)
from pher_learner_node.experiments.figures import plot_bands
from pher_learner_node.run_folder import CONFIG_NAME, PROGRESS_NAME

RUNS = "runs"
TABLE_NAME = "table.md"
INTERIM_SUFFIX = "-interim"
"""An unfinished grid's committed folder is ``<results folder><INTERIM_SUFFIX>`` (figure6_grids.py --interim)."""
SEED_FOLDER = re.compile(r"^seed(\d+)$")


def export_runs(
    grid_dir: Path,
    results_dir: Path,
    modes: Iterable[str] | None = None,
    epochs: int | None = None,
    seeds: Iterable[int] | None = None,
) -> int:
    """Copy ``<mode>/seed<k>/{progress.csv,config.yaml}`` from the grid; returns runs copied.

    With ``epochs``, only the first ``epochs`` rows of each CSV are kept, so every mode is
    committed at the grid's budget even if some run was trained further before; with ``seeds``,
    only those seeds' runs."""
    wanted = set(modes) if modes is not None else None
    wanted_seeds = {f"seed{seed}" for seed in seeds} if seeds is not None else None
    copied = 0
    for progress in sorted(grid_dir.glob(f"*/seed*/{PROGRESS_NAME}")):
        run = progress.parent
        mode = run.parent.name
        if (wanted is not None and mode not in wanted) or not SEED_FOLDER.match(run.name):
            continue
        if wanted_seeds is not None and run.name not in wanted_seeds:
            continue
        target = results_dir / RUNS / mode / run.name
        target.mkdir(parents=True, exist_ok=True)
        if epochs is None:
            shutil.copyfile(progress, target / PROGRESS_NAME)
        else:
            lines = progress.read_text().splitlines(keepends=True)
            (target / PROGRESS_NAME).write_text("".join(lines[: epochs + 1]))
        if (run / CONFIG_NAME).is_file():
            shutil.copyfile(run / CONFIG_NAME, target / CONFIG_NAME)
        copied += 1
    return copied


def load_runs(results_dir: Path, modes: Sequence[str] | None = None) -> list[RunCurve]:
    """Every ``runs/<mode>/seed<k>/progress.csv`` under ``results_dir`` (modes in the given order,
    else alphabetical), skipping runs with no finished epoch."""
    root = results_dir / RUNS
    if not root.is_dir():
        raise ResultsError(f"no {root} folder: nothing to plot")
    found = sorted(p.name for p in root.iterdir() if p.is_dir())
    order = [m for m in modes if m in found] if modes is not None else found
    curves = []
    for mode in order:
        for run in sorted((root / mode).iterdir()):
            match = SEED_FOLDER.match(run.name)
            if match and (run / PROGRESS_NAME).is_file():
                curve = read_run_csv(run / PROGRESS_NAME, mode, int(match.group(1)))
                if len(curve):
                    curves.append(curve)
    return curves


def write_report(
    curves: Sequence[RunCurve],
    results_dir: Path,
    title: str,
    png_name: str,
    thresholds: Iterable[float] = DEFAULT_THRESHOLDS,
    header: str = "",
) -> tuple[Path, str]:
    """Plot the bands and write ``table.md``; returns (PNG path, table text)."""
    groups = group_by_mode(curves)
    if not groups:
        raise ResultsError(f"no finished epoch in any run under {results_dir}")
    png = plot_bands([band(group) for group in groups.values()], results_dir / png_name, title)
    table = format_table(summaries_by_mode(groups, thresholds))
    (results_dir / TABLE_NAME).write_text(header + table)
    return png, table


def figure_title(label: str) -> str:
    """The title of a results folder's figure: ``label`` (its env id, or an interim grid's heading)
    and what the bands mean."""
    return f"{label}: median test success, band = interquartile range over seeds"


def interim_folder(results_dir: Path) -> Path:
    """The interim sibling of ``results_dir``: where an unfinished grid's runs so far are committed."""
    return results_dir.with_name(results_dir.name + INTERIM_SUFFIX)


def table_heading(results_dir: Path) -> tuple[str, str] | None:
    """The heading and notes ``results_dir/table.md`` has above its table, as (heading text, preamble).

    ``compare.py --plot-only`` keeps them, so a folder that names itself (an interim grid:
    "HandManipulateBlock-v1 (interim, 90 epochs)") is not renamed to its env id when it is replotted.
    None when there is no table.md, or it does not open with a ``# `` heading line.
    """
    path = results_dir / TABLE_NAME
    if not path.is_file():
        return None
    text = path.read_text()
    if not text.startswith("# "):
        return None
    table_at = text.find("\n| ")
    preamble = text if table_at < 0 else text[: table_at + 1]
    return preamble.splitlines()[0][2:].strip(), preamble
