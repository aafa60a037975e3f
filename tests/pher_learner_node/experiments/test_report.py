"""Exporting a grid's CSVs into a results folder and reading them back."""

from __future__ import annotations

from pathlib import Path

import pytest

from pher_learner_node.experiments.aggregate import ResultsError
from pher_learner_node.experiments.report import (
    export_runs,
    figure_title,
    interim_folder,
    load_runs,
    table_heading,
    write_report,
)


def make_run(grid: Path, mode: str, seed: int, epochs: int) -> None:
    folder = grid / mode / f"seed{seed}"
    folder.mkdir(parents=True)
    rows = "".join(f"{e},{e * 1000},{min(1.0, e / 4):.2f},{e * 2.0}\n" for e in range(1, epochs + 1))
    (folder / "progress.csv").write_text("epoch,env_steps,test_success,wall_s\n" + rows)
    (folder / "config.yaml").write_text(f"replay:\n  mode: {mode}\n")
    (folder / "checkpoint.pt").write_bytes(b"not exported")


def test_export_truncates_to_the_budget_and_skips_checkpoints(tmp_path: Path) -> None:
    grid, results = tmp_path / "grid", tmp_path / "results"
    make_run(grid, "uniform", 0, 5)
    make_run(grid, "pher", 0, 3)
    make_run(grid, "none", 1, 3)
    assert export_runs(grid, results, ["uniform", "pher"], epochs=4) == 2
    assert not (results / "runs" / "none").exists()
    assert not list(results.rglob("checkpoint.pt"))
    curves = load_runs(results, ["pher", "uniform"])
    assert [(c.mode, c.seed, len(c)) for c in curves] == [("pher", 0, 3), ("uniform", 0, 4)]
    assert (results / "runs" / "uniform" / "seed0" / "config.yaml").read_text().startswith("replay:")
    png, table = write_report(curves, results, "test", "test.png", (0.5,))
    assert png.stat().st_size > 0
    assert "| pher | 1 | 3 | 3,000 | 2,000 (1/1) | 4 |" in table
    assert (results / "table.md").read_text() == table


def test_load_runs_without_results_fails(tmp_path: Path) -> None:
    with pytest.raises(ResultsError, match="nothing to plot"):
        load_runs(tmp_path)


def test_table_heading_is_the_text_above_the_table(tmp_path: Path) -> None:
    assert table_heading(tmp_path) is None  # no table.md
    (tmp_path / "table.md").write_text("| mode | seeds |\n|---|---|\n")
    assert table_heading(tmp_path) is None  # no heading line
    preamble = "# Hand (interim, 9 epochs)\n\nNot finished.\n\n"
    (tmp_path / "table.md").write_text(preamble + "| mode | seeds |\n|---|---|\n")
    assert table_heading(tmp_path) == ("Hand (interim, 9 epochs)", preamble)
    (tmp_path / "table.md").write_text("# Only a heading\n")
    assert table_heading(tmp_path) == ("Only a heading", "# Only a heading\n")


def test_interim_folder_and_figure_title_are_spelled_once(tmp_path: Path) -> None:
    """figure6_grids --interim writes, and plot_figure6 reads, the same sibling folder; compare.py and the
    interim export title their figures alike (each is spelled out once)."""
    assert interim_folder(tmp_path / "HandManipulateBlock-v1") == tmp_path / "HandManipulateBlock-v1-interim"
    assert figure_title("FetchSlide-v4").startswith("FetchSlide-v4: median test success")
