"""The committed results regenerate from the committed CSVs (what the issue's check does).

Every committed result folder holds its per-run CSVs and configs, so a clean clone can regenerate its
figures and tables (``--plot-only``). A ``.gitignore`` entry such as a bare ``runs/`` would also match
``docs/results/<env>/runs/``; this test reads what git tracks, so a result folder whose CSVs are not in
git fails here.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from pher_learner_node.experiments.aggregate import DEFAULT_THRESHOLDS, format_table, group_by_mode, summaries_by_mode
from pher_learner_node.experiments.report import load_runs
from pher_learner_node.experiments.search import (
    SEARCH_FILE,
    format_search_table,
    summarize_candidate,
)

RESULTS = Path(__file__).resolve().parents[3] / "docs" / "results"
GRIDS = sorted(path.parent for path in RESULTS.glob("*/grid.yaml"))
SEARCHES = sorted(path.parent for path in RESULTS.glob(f"*/{SEARCH_FILE}"))


def test_the_results_folders_are_there() -> None:
    """Every task has a grid folder: ``<env>`` or ``<env>-<variant>`` (e.g. the 120k grids kept beside
    the Figure 6 ones)."""
    names = {folder.name for folder in GRIDS}
    for env in ("FetchReach-v4", "FetchPush-v4", "FetchPickAndPlace-v4", "FetchSlide-v4", "HandManipulateBlock-v1"):
        assert any(name == env or name.startswith(f"{env}-") for name in names), env
    assert [folder.name for folder in SEARCHES] == ["FetchPickAndPlace-v4-search", "FetchPush-v4-search"]


@pytest.mark.parametrize("folder", GRIDS, ids=lambda folder: folder.name)
def test_grid_table_regenerates_from_the_committed_csvs(folder: Path) -> None:
    grid = yaml.safe_load((folder / "grid.yaml").read_text())
    curves = load_runs(folder, grid["modes"])
    assert {(c.mode, c.seed) for c in curves} == {(m, s) for m in grid["modes"] for s in grid["seeds"]}
    assert all(len(c) == grid["epochs"] for c in curves), "a committed run is shorter than the grid's budget"
    for curve in curves:
        assert (folder / "runs" / curve.mode / f"seed{curve.seed}" / "config.yaml").is_file()
    table = format_table(summaries_by_mode(group_by_mode(curves), DEFAULT_THRESHOLDS))
    assert (folder / "table.md").read_text().endswith(table)


@pytest.mark.parametrize("folder", SEARCHES, ids=lambda folder: folder.name)
def test_search_table_regenerates_from_the_committed_csvs(folder: Path) -> None:
    recorded = yaml.safe_load((folder / SEARCH_FILE).read_text())
    curves = group_by_mode(load_runs(folder, list(recorded["candidates"])))
    assert set(curves) == set(recorded["candidates"])
    results = [summarize_candidate(name, runs, float(recorded["target"])) for name, runs in curves.items()]
    table = format_search_table(results, recorded["candidates"], float(recorded["target"]))
    assert table in (folder / "table.md").read_text()


STACK_CHECKS = sorted(path.parent for path in RESULTS.glob("*/check_command.txt"))


def test_the_stack_learning_check_is_committed() -> None:
    assert [folder.name for folder in STACK_CHECKS] == ["run_stack_packed"]


@pytest.mark.parametrize("folder", STACK_CHECKS, ids=lambda folder: folder.name)
def test_stack_check_table_regenerates_from_the_committed_csvs(
    folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A learning check read by scripts/plot_precision_check.py (``check_command.txt``): its ``table.md`` is what
    the command prints from the committed CSVs, and every run it reads is committed with its config."""
    import shlex
    import sys

    sys.path.insert(0, str(RESULTS.parents[1] / "scripts"))
    from plot_precision_check import main as check_main

    words = shlex.split((folder / "check_command.txt").read_text())
    assert words[:2] == ["python", "scripts/plot_precision_check.py"], words
    argv = [str(RESULTS.parents[1] / w) if w.startswith("docs/") else w for w in words[2:]]
    argv[argv.index("--out") + 1] = str(tmp_path / "check.png")
    assert check_main(argv) == 0
    table = "\n".join(line for line in capsys.readouterr().out.splitlines() if line.startswith("|"))
    assert table in (folder / "table.md").read_text()
    for candidate in (argv[i + 1] for i, word in enumerate(argv) if word == "--candidate"):
        for run in sorted(Path(candidate).glob("runs/pher/seed*")):
            assert {"progress.csv", "params.yaml", "summary.json"} <= {p.name for p in run.iterdir()}, run
