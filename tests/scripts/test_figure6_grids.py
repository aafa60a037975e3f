"""scripts/figure6_grids.py: every grid is a valid compare.py command whose train_local config (the
task overlay under config/env/) resolves, whose budget is the issue's, and the Slide grids continue
each other's runs (same grid folder and train_local arguments)."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))

import compare  # noqa: E402
import figure6_grids  # noqa: E402

from pher_learner_node.config import MatmulPrecision, UpdatePath, fastest_matmul_precision  # noqa: E402
from pher_learner_node.experiments.grid import (  # noqa: E402
    GridSpec,
    epochs_for_budget,
    split_passthrough,
    steps_per_epoch,
    train_local_config,
    write_grid_file,
)
from pher_learner_node.stack.settings import resolve  # noqa: E402

GRIDS = figure6_grids.grids(best="pher_weighted_pairs")
EPOCHS = {"pickandplace": 100, "slide-ablation": 98, "slide-pairs": 98, "slide": 198, "slide-best": 198, "hand": 100}
"""Epochs each budget comes to: 5000 env steps per Fetch epoch (Slide after its 10k warm-up steps),
10000 per Hand epoch."""


@pytest.mark.parametrize("name", list(GRIDS))
def test_each_grid_is_a_compare_command_with_the_issues_budget(name: str) -> None:
    grid = GRIDS[name]
    own, extra = split_passthrough(grid.compare_args())
    args = compare.build_parser().parse_args(own)
    assert args.jobs == 2 and extra[extra.index("--torch-threads") + 1] == "1"
    config = train_local_config(["--env", grid.env_id, *extra])
    assert config.train.torch_threads == 1
    if name != "pickandplace":  # pinned: the fused update, the sequential loop
        assert config.ddpg.update_path is UpdatePath.FUSED and not config.train.overlap_updates
    assert config.replay.beta0 == 0.0  # the paper's schedule: β from 0 to 1
    per_epoch, warmup = steps_per_epoch(grid.env_id, extra)
    epochs = epochs_for_budget(args.env_steps, per_epoch, warmup)
    assert epochs == EPOCHS[name]
    assert warmup + epochs * per_epoch >= args.env_steps
    assert set(grid.modes) >= {"uniform", "pher", "pher_weighted"}
    # the β schedule reaches 1 within the grid's budget
    assert (
        epochs * config.train.cycles_per_epoch * config.train.updates_per_cycle >= config.replay.beta_annealing_updates
    )


def test_the_overlays_budget_is_the_full_grid_and_run_stack_applies_it() -> None:
    """The stack's DDPG config equals each grid's except for the precision, which is compared on its own: the
    Hand grid pins fp32, and the stack's default (``fastest_matmul_precision``) is bf16 on a CPU with native
    bf16."""
    for name in ("pickandplace", "slide", "hand"):
        grid = GRIDS[name]
        stack = resolve(grid.env_id, {}, {}).learner_config
        local = train_local_config(["--env", grid.env_id, *split_passthrough(grid.compare_args())[1]])
        assert stack.train.epochs == local.train.epochs == EPOCHS[name]
        # the same task config, except that the grids anneal β from 0 (the paper's schedule)
        assert local.replay.beta0 == 0.0
        assert stack.replay == dataclasses.replace(local.replay, beta0=stack.replay.beta0)
        # the same DDPG config, except the precision that a grid may pin (Hand: fp32 on every CPU)
        assert stack.ddpg == dataclasses.replace(local.ddpg, matmul_precision=stack.ddpg.matmul_precision)
        pinned = MatmulPrecision.FP32 if name == "hand" else fastest_matmul_precision()
        assert local.ddpg.matmul_precision is pinned


def test_the_committed_pickandplace_grid_is_rerun_by_the_same_command() -> None:
    """Its grid.yaml refuses other train_local arguments: pins added later must not reach it."""
    committed = (ROOT / "docs" / "results" / "FetchPickAndPlace-v4" / "command.txt").read_text().split()
    ours = ["python", "scripts/compare.py", *GRIDS["pickandplace"].compare_args(jobs=3)]
    assert split_passthrough(committed)[1] == split_passthrough(ours)[1]


def test_slide_grids_share_runs() -> None:
    """The 1M Slide grid resumes the ablation's 500k runs: same grid folder, same train_local args."""
    slide = [GRIDS[name] for name in ("slide-ablation", "slide-pairs", "slide", "slide-best")]
    assert len({tuple(split_passthrough(g.compare_args())[1]) for g in slide}) == 1
    assert len({g.compare_args()[g.compare_args().index("--grid-dir") + 1] for g in slide}) == 1


def test_cli_prints_and_refuses_bad_requests() -> None:
    script = ROOT / "scripts" / "figure6_grids.py"
    printed = subprocess.run([sys.executable, str(script), "--print"], capture_output=True, text=True, check=True)
    assert printed.stdout.count("python scripts/compare.py") == 5  # slide-best needs --best
    for bad in (["slide-best"], ["nosuchgrid"], []):
        result = subprocess.run([sys.executable, str(script), *bad], capture_output=True, text=True)
        assert result.returncode == 2 and result.stderr.strip()


def test_status_counts_each_run_from_its_progress_csv(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def run_folder(mode: str, seed: int, epochs: int, checkpoint: bool) -> None:
        folder = tmp_path / "HandManipulateBlock-v1" / mode / f"seed{seed}"
        folder.mkdir(parents=True)
        rows = "".join(f"{e},{e * 10000}\n" for e in range(1, epochs + 1))
        (folder / "progress.csv").write_text("epoch,env_steps\n" + rows)
        if checkpoint:
            (folder / "checkpoint.pt").write_bytes(b"")

    run_folder("uniform", 0, 100, True)
    run_folder("pher", 0, 40, True)
    run_folder("pher_weighted", 1, 130, True)  # beyond the budget (a longer grid): counted as 100
    results = tmp_path / "results"
    assert figure6_grids.main(["--status", "hand", "--runs-root", str(tmp_path), "--results-root", str(results)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out.pop() == f"  committed: nothing ({results / 'HandManipulateBlock-v1' / 'grid.yaml'} does not exist)"
    assert (
        out[0]
        == f"# hand: HandManipulateBlock-v1, 1,000,000 env steps = 100 epochs per run, in {tmp_path / 'HandManipulateBlock-v1'}"
    )
    rows = {" ".join(line.split()[:3]): line.split()[3:] for line in out[1:-1]}
    assert rows["uniform seed 0:"] == ["100/100", "done"]
    assert rows["pher seed 0:"] == ["40/100", "resume"]
    assert rows["pher_weighted seed 0:"] == ["0/100", "new"]
    assert rows["pher_weighted seed 1:"] == ["100/100", "done"]
    assert len(rows) == 6
    assert out[-1] == "  total 240/600 epochs (40.0 %)"


def test_status_says_what_is_committed(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``--status`` also says what docs/results holds, since the run folders are not committed (from the run
    folders alone, every finished grid would read 0 epochs on a fresh clone)."""
    assert figure6_grids.main(["--status", "pickandplace", "--runs-root", str(tmp_path)]) == 0
    folder = ROOT / "docs" / "results" / "FetchPickAndPlace-v4"
    assert capsys.readouterr().out.splitlines()[-1] == (
        f"  committed: 3 modes x 3 seeds at 100 epochs in {folder} (the whole grid)"
    )
    short = tmp_path / "results" / "HandManipulateBlock-v1"  # like the 30k smoke runs: 1 seed, 3 epochs
    short.mkdir(parents=True)
    write_grid_file(short / "grid.yaml", GridSpec("HandManipulateBlock-v1", ("uniform", "pher"), (0,), 3, ()))
    assert figure6_grids.main(["--status", "hand", "--runs-root", str(tmp_path),
                               "--results-root", str(tmp_path / "results")]) == 0  # fmt: skip
    assert capsys.readouterr().out.splitlines()[-1] == (
        f"  committed: 2 modes x 1 seeds at 3 epochs in {short} (not yet the whole grid)"
    )


def test_status_marks_an_optional_grid_as_optional(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """slide-pairs, run only if the ablation's variants do not separate (they do), is marked optional rather
    than "not yet the whole grid" as if it were owed."""
    assert figure6_grids.main(["--status", "slide-pairs", "--runs-root", str(tmp_path)]) == 0
    folder = ROOT / "docs" / "results" / "FetchSlide-v4-ablation"
    last = capsys.readouterr().out.splitlines()[-1]
    assert last.startswith("  committed: ") and last.endswith(
        f"in {folder} (optional, only if the first variants do not separate)"
    ), last
    assert [name for name, grid in GRIDS.items() if grid.optional] == ["slide-pairs"]


def test_interim_selection_takes_the_largest_complete_block() -> None:
    modes, seeds = ("uniform", "pher", "pher_weighted"), (0, 1)
    reached = {("uniform", 0): 80, ("pher", 0): 78, ("pher_weighted", 0): 0, ("uniform", 1): 3}
    assert figure6_grids.interim_selection(reached, modes, seeds) == (["uniform", "pher"], [0], 78)
    reached.update({("pher_weighted", 0): 5, ("pher", 1): 2, ("pher_weighted", 1): 1})
    assert figure6_grids.interim_selection(reached, modes, seeds) == (list(modes), [0, 1], 1)
    assert figure6_grids.interim_selection({}, modes, seeds) == ([], [], 0)


def test_interim_commits_the_started_runs_as_a_folder_that_regenerates(tmp_path: Path) -> None:
    """An unfinished grid's runs, cut to a common length, in the layout the committed-results test
    checks (every mode x seed at grid.yaml's epochs, each with its config.yaml, table.md regenerating)."""
    import yaml

    from pher_learner_node.experiments.aggregate import (
        DEFAULT_THRESHOLDS,
        format_table,
        group_by_mode,
        summaries_by_mode,
    )
    from pher_learner_node.experiments.report import load_runs

    committed = ROOT / "docs" / "results" / "HandManipulateBlock-v1" / "runs"
    runs = tmp_path / "runs" / "HandManipulateBlock-v1"
    for mode, seed, epochs in (("uniform", 0, 3), ("pher", 0, 2), ("uniform", 1, 1)):
        folder = runs / mode / f"seed{seed}"
        folder.mkdir(parents=True)
        lines = (committed / mode / "seed0" / "progress.csv").read_text().splitlines(keepends=True)
        (folder / "progress.csv").write_text("".join(lines[: epochs + 1]))
        (folder / "config.yaml").write_text((committed / mode / "seed0" / "config.yaml").read_text())
    results = tmp_path / "results"
    assert figure6_grids.main(["--interim", "hand", "--runs-root", str(tmp_path / "runs"),
                               "--results-root", str(results)]) == 0  # fmt: skip
    folder = results / "HandManipulateBlock-v1-interim"
    grid = yaml.safe_load((folder / "grid.yaml").read_text())
    assert (grid["modes"], grid["seeds"], grid["epochs"]) == (["uniform", "pher"], [0], 2)
    assert "--ddpg.matmul_precision" in grid["extra_args"]
    curves = load_runs(folder, grid["modes"])
    assert sorted((c.mode, c.seed, len(c)) for c in curves) == [("pher", 0, 2), ("uniform", 0, 2)]
    assert all((folder / "runs" / c.mode / "seed0" / "config.yaml").is_file() for c in curves)
    table = format_table(summaries_by_mode(group_by_mode(curves), DEFAULT_THRESHOLDS))
    assert (folder / "table.md").read_text().endswith(table)
    assert (folder / "HandManipulateBlock-v1.png").stat().st_size > 0
    assert (folder / "learner_stats.png").read_bytes().startswith(b"\x89PNG")
    # command.txt names the --runs-root / --results-root the export was made with, so it reproduces the
    # folder it sits in.
    expected = (
        f"python scripts/figure6_grids.py --interim hand --runs-root {tmp_path / 'runs'} --results-root {results}"
    )
    assert (folder / "command.txt").read_text() == expected + "\n"
    heading = "# HandManipulateBlock-v1 (interim, 2 epochs)\n\nThe grid is not finished"
    assert (folder / "table.md").read_text().startswith(heading)
    # compare.py --plot-only (the folder's own Regenerate line) keeps the folder's heading, "interim"
    # included, rather than rewriting it as "# HandManipulateBlock-v1".
    (folder / "table.md").write_text((folder / "table.md").read_text().replace(table, ""))
    assert compare.main(["--env", "HandManipulateBlock-v1", "--results-dir", str(folder), "--plot-only"]) == 0
    assert (folder / "table.md").read_text().startswith(heading)
    assert (folder / "table.md").read_text().endswith(table)
    # a second export replaces the folder whole; a grid with no finished epoch is refused
    (folder / "stale.txt").write_text("")
    assert figure6_grids.main(["--interim", "hand", "--runs-root", str(tmp_path / "runs"),
                               "--results-root", str(results)]) == 0  # fmt: skip
    assert not (folder / "stale.txt").exists()
    assert figure6_grids.main(["--interim", "pickandplace", "--runs-root", str(tmp_path / "runs"),
                               "--results-root", str(results)]) == 2  # fmt: skip


def test_status_without_best_includes_the_committed_slide_best(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--status`` without ``--best`` lists slide-best too, with the committed best variant."""
    assert figure6_grids.main(["--status", "--runs-root", str(tmp_path)]) == 0
    headers = [line for line in capsys.readouterr().out.splitlines() if line.startswith("# ")]
    assert [line.split(":")[0] for line in headers] == [f"# {name}" for name in figure6_grids.ORDER]
    assert figure6_grids.ABLATION_BEST in figure6_grids.grids(figure6_grids.ABLATION_BEST)["slide-best"].modes


def test_interim_command_names_only_what_differs_from_the_defaults(tmp_path: Path) -> None:
    """The default roots are left out; slide-best keeps its --best variant (without it the line fails)."""
    runs, results = figure6_grids.DEFAULT_RUNS_ROOT, figure6_grids.DEFAULT_RESULTS_ROOT
    assert (
        figure6_grids.interim_command("hand", None, runs, results) == "python scripts/figure6_grids.py --interim hand"
    )
    line = figure6_grids.interim_command("slide-best", "pher_weighted_per_tree", tmp_path / "r", results)
    assert (
        line
        == f"python scripts/figure6_grids.py --interim slide-best --best pher_weighted_per_tree --runs-root {tmp_path / 'r'}"
    )
    assert "--best" not in figure6_grids.interim_command("hand", "pher_weighted_per_tree", runs, results)
