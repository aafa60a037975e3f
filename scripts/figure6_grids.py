#!/usr/bin/env python3
"""The PHER paper's Figure 6 grids (its four tasks and the hindsight-weighting ablation), resumable.

    python scripts/figure6_grids.py --print                 # the exact compare.py commands
    python scripts/figure6_grids.py pickandplace            # run one grid (2 runs at a time)
    python scripts/figure6_grids.py slide-best --best pher_weighted_per_tree
    python scripts/figure6_grids.py --status                # every grid's runs: epochs done of the budget

Each grid is one ``scripts/compare.py`` command: 2 train_local runs at a time, ``--torch-threads 1``,
the task's overlay ``config/env/<env>.yaml`` for every mode (``--params-file``), the paper's β schedule
(``--replay.beta0 0``: β annealed from 0 to 1, since these grids test the paper's claims; the committed
FetchPush grid used Schaul's β0 = 0.4), run folders under
``runs/figure6/<env>`` (not committed), results (CSVs, configs, figure, table, grid.yaml,
command.txt) under ``docs/results/``. Rerunning a grid's command skips its finished runs and resumes
the others from their last epoch checkpoint, so a grid survives any number of interruptions
(Ctrl-C or SIGTERM lose at most the running epoch of each running run). The Slide grids share one
run folder: the 1M-step grid continues the ablation's 500k-step runs of the same modes and seeds.
Order (cheapest first, as the issue asks): pickandplace, slide-ablation, (slide-pairs), slide,
slide-best, hand. See docs/results/README.md, "Figure 6 grids: how to run", for the budget.
"""

from __future__ import annotations

import argparse
import shlex
import shutil
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPOSITORY))

from pher_msgs_py.exit_codes import ExitCode  # noqa: E402

DEFAULT_RUNS_ROOT = REPOSITORY / "runs" / "figure6"
DEFAULT_RESULTS_ROOT = REPOSITORY / "docs" / "results"

PAPER_BETA0 = 0.0
"""The PHER paper anneals β "from 0 in the beginning to 1"."""
REFERENCE_MODES = ("uniform", "pher", "pher_weighted")
VARIANTS = ("pher_weighted_per_tree", "pher_weighted_hindsight_beta0")
PAIRS = "pher_weighted_pairs"
ABLATION_BEST = "pher_weighted_per_tree"
"""The slide-ablation's best variant (docs/results/FetchSlide-v4-ablation), which slide-best ran at 1M;
``--status`` shows slide-best with it when no ``--best`` is given."""
PINNED = ("--ddpg.update_path", "fused", "--train.overlap_updates", "false")
"""The fused update (the default, which passed its FetchPush learning check) and the sequential
loop (three runs at a time already fill both cores, so overlapping a run's rollouts gains nothing)."""

FP32 = ("--ddpg.matmul_precision", "fp32")
"""The Hand grid's arithmetic: its runs were started on a CPU without native bf16 (an AVX2-only
AMD EPYC), where fp32 is the default and bf16 30x slower; pinned so the grid resumes in fp32 on
any CPU (an AMX machine would otherwise default to bf16 and compare.py would refuse the new config)."""


@dataclass(frozen=True)
class Grid:
    """One compare.py grid."""

    env_id: str
    modes: tuple[str, ...]
    seeds: tuple[int, ...]
    env_steps: int
    results_name: str
    """Folder under docs/results/."""
    purpose: str
    pinned: tuple[str, ...] = ()
    """train_local arguments that fix settings whose defaults changed or may change while the grid
    runs (a grid folder's runs must share one config; compare.py refuses a new run whose config
    differs from the grid's existing runs, so a later default change would otherwise stop the grid).
    Empty for the PickAndPlace grid, created before there was anything to pin."""
    optional: bool = False
    """Run only if its ``purpose`` says so (``--status`` says so instead of "not yet the whole grid")."""

    def compare_args(self, jobs: int = 2) -> list[str]:
        """The compare.py arguments (after ``python scripts/compare.py``)."""
        return [
            "--env", self.env_id, "--modes", *self.modes, "--seeds", *map(str, self.seeds),
            "--env-steps", str(self.env_steps), "--jobs", str(jobs),
            "--grid-dir", f"runs/figure6/{self.env_id}", "--results-dir", f"docs/results/{self.results_name}",
            "--", "--params-file", f"config/env/{self.env_id}.yaml", "--replay.beta0", str(PAPER_BETA0),
            "--torch-threads", "1", *self.pinned,
        ]  # fmt: skip


def grids(best: str | None = None) -> dict[str, Grid]:
    """The grids by name; ``slide-best`` needs the ablation's ``best`` variant."""
    table = {
        "pickandplace": Grid("FetchPickAndPlace-v4", REFERENCE_MODES, (0, 1, 2), 500_000, "FetchPickAndPlace-v4",
                             "PHER solves it faster and ends higher than HER"),
        "slide-ablation": Grid("FetchSlide-v4", (*REFERENCE_MODES, *VARIANTS), (0, 1, 2), 500_000,
                               "FetchSlide-v4-ablation", "which hindsight weighting removes PHER's deficit", PINNED),
        "slide-pairs": Grid("FetchSlide-v4", (*REFERENCE_MODES, *VARIANTS, PAIRS), (0, 1, 2), 500_000,
                            "FetchSlide-v4-ablation", "only if the first variants do not separate", PINNED, optional=True),
        "slide": Grid("FetchSlide-v4", REFERENCE_MODES, (0, 1, 2), 1_000_000, "FetchSlide-v4",
                      "PHER is worse than HER; continues the ablation's runs", PINNED),
        "hand": Grid("HandManipulateBlock-v1", REFERENCE_MODES, (0, 1), 1_000_000, "HandManipulateBlock-v1",
                     "PHER is worse than HER (1M of the published ~40M env steps)", (*PINNED, *FP32)),
    }  # fmt: skip
    if best is not None:
        table["slide-best"] = Grid("FetchSlide-v4", (*REFERENCE_MODES, best), (0, 1, 2), 1_000_000, "FetchSlide-v4",
                                   f"the best ablation variant ({best}) at the full budget", PINNED)  # fmt: skip
    return table


ORDER = ("pickandplace", "slide-ablation", "slide-pairs", "slide", "slide-best", "hand")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "grids", nargs="*", metavar="GRID", help=f"any of {', '.join(ORDER)} (default with --print: all)"
    )
    parser.add_argument("--best", choices=[*VARIANTS, PAIRS], help="the ablation's best variant (for slide-best)")
    parser.add_argument("--jobs", type=int, default=2, help="train_local runs at a time (default 2)")
    parser.add_argument("--print", action="store_true", help="print the commands instead of running them")
    parser.add_argument("--status", action="store_true",
                        help="print each grid's runs (epochs done of its budget, from their progress.csv) and exit")  # fmt: skip
    parser.add_argument("--runs-root", type=Path, default=DEFAULT_RUNS_ROOT,
                        help="where --status and --interim look for the run folders (default runs/figure6)")  # fmt: skip
    parser.add_argument("--interim", action="store_true",
                        help="commit what an unfinished grid has so far: copy its started runs, cut to the epochs "
                             "all of them reached, to docs/results/<results folder>-interim with a figure and table")  # fmt: skip
    parser.add_argument("--results-root", type=Path, default=DEFAULT_RESULTS_ROOT,
                        help="where --interim writes and --status reads the committed grids (default docs/results)")  # fmt: skip
    return parser


INTERIM_WINDOW = 10
"""Epochs in each trailing mean of an interim's learner_stats.png (``plot_learner_stats.py --window``)."""
INTERIM_STATISTICS = ("test_success", "train_success", "mean_q", "mean_abs_td")
"""Its panels (``plot_learner_stats.py --statistics``)."""


def interim_selection(reached: dict[tuple[str, int], int], modes: Sequence[str],
                      seeds: Sequence[int]) -> tuple[list[str], list[int], int]:  # fmt: skip
    """The largest complete (modes x seeds) block of started runs (``reached``: epochs done per
    (mode, seed), 0 for none) and the epochs every run in it reached: (modes, seeds, epochs).

    A results folder holds every mode for every seed at one length (what ``compare.py --plot-only``
    and the committed-results test expect). Seeds are taken in order, the first ``k`` of them for
    the ``k`` that covers the most runs; ties go to fewer seeds (more modes to compare)."""
    best: tuple[list[str], list[int]] = ([], [])
    for count in range(1, len(seeds) + 1):
        chosen = list(seeds[:count])
        complete = [mode for mode in modes if all(reached.get((mode, seed), 0) > 0 for seed in chosen)]
        if complete and len(complete) * count > len(best[0]) * len(best[1]):
            best = (complete, chosen)
    if not best[0]:
        return [], [], 0
    return best[0], best[1], min(reached[mode, seed] for mode in best[0] for seed in best[1])


def interim_command(name: str, best: str | None, runs_root: Path, results_root: Path) -> str:
    """The ``figure6_grids.py --interim`` line that rewrites an interim folder: the grid, its ``--best``
    variant, and each root that is not the default (so command.txt reproduces the export it sits in)."""
    from pher_learner_node.experiments.grid import relative_to_repository

    words = ["python", "scripts/figure6_grids.py", "--interim", name]
    if best is not None and name == "slide-best":
        words += ["--best", best]
    if runs_root.resolve() != DEFAULT_RUNS_ROOT.resolve():
        words += ["--runs-root", relative_to_repository(runs_root)]
    if results_root.resolve() != DEFAULT_RESULTS_ROOT.resolve():
        words += ["--results-root", relative_to_repository(results_root)]
    return shlex.join(words)


def export_interim(name: str, grid: Grid, runs_root: Path, results_root: Path, best: str | None = None) -> Path:
    """Copy the started runs of ``grid`` (the largest complete block, cut to a common length) to
    ``<results_root>/<results_name>-interim`` with grid.yaml, command.txt (``interim_command``: the
    line that rewrites this folder), figure, table and learner_stats.png (where success has not
    separated yet, the critic's statistics may have)."""
    from pher_learner_node.experiments.grid import (
        GRID_FILE,
        GridSpec,
        relative_to_repository,
        split_passthrough,
        write_grid_file,
    )
    from pher_learner_node.experiments.learner_stats import Statistic, plot_learner_stats
    from pher_learner_node.experiments.learner_stats import runs_root as runs_root_of
    from pher_learner_node.experiments.report import (
        export_runs,
        figure_title,
        interim_folder,
        load_runs,
        write_report,
    )
    from pher_learner_node.run_folder import finished_epochs

    folder = runs_root / grid.env_id
    reached = {
        (mode, seed): finished_epochs(folder / mode / f"seed{seed}") for mode in grid.modes for seed in grid.seeds
    }
    modes, seeds, epochs = interim_selection(reached, grid.modes, grid.seeds)
    if not modes:
        raise ValueError(f"{name}: no run in {folder} has finished an epoch yet")
    results_dir = interim_folder(results_root / grid.results_name)
    if results_dir.exists():
        shutil.rmtree(results_dir)  # an interim folder is replaced whole, never merged
    results_dir.mkdir(parents=True)
    export_runs(folder, results_dir, modes, epochs, seeds)
    extra = split_passthrough(grid.compare_args())[1]
    write_grid_file(results_dir / GRID_FILE, GridSpec(grid.env_id, tuple(modes), tuple(seeds), epochs, tuple(extra)))
    (results_dir / "command.txt").write_text(interim_command(name, best, runs_root, results_root) + "\n")
    label = f"{grid.env_id} (interim, {epochs} epochs)"
    header = (f"# {label}\n\nThe grid is not finished: these are the first {epochs} epochs of its "
              f"{grid.env_steps:,}-env-step runs, as far as every listed mode and seed got.\n\n"
              f"Regenerate: `python scripts/compare.py --env {grid.env_id} --results-dir {relative_to_repository(results_dir)} --plot-only`\n\n")  # fmt: skip
    write_report(load_runs(results_dir, modes), results_dir, figure_title(label), f"{grid.env_id}.png", header=header)
    statistics = [Statistic(name) for name in INTERIM_STATISTICS]
    plot_learner_stats(runs_root_of(results_dir), results_dir / "learner_stats.png", INTERIM_WINDOW, statistics, modes)
    return results_dir


def committed_line(grid: Grid, epochs: int, results_root: Path) -> str:
    """What ``<results_root>/<results_name>/grid.yaml`` says was committed, and whether it covers
    ``grid`` at ``epochs`` (run folders are not committed: on a new machine a finished grid's runs read 0)."""
    import yaml

    from pher_learner_node.experiments.grid import GRID_FILE

    path = results_root / grid.results_name / GRID_FILE
    if not path.is_file():
        return f"  committed: nothing ({path} does not exist)"
    recorded = yaml.safe_load(path.read_text()) or {}
    modes, seeds = list(recorded.get("modes", [])), list(recorded.get("seeds", []))
    reached = int(recorded.get("epochs", 0))
    covers = set(grid.modes) <= set(modes) and set(grid.seeds) <= set(seeds) and reached >= epochs
    verdict = (
        "the whole grid" if covers else (f"optional, {grid.purpose}" if grid.optional else "not yet the whole grid")
    )
    return f"  committed: {len(modes)} modes x {len(seeds)} seeds at {reached} epochs in {path.parent} ({verdict})"


def status_lines(name: str, grid: Grid, runs_root: Path, results_root: Path) -> list[str]:
    """One grid's state: a line per run (epochs done of the budget, done / resume / new), the total,
    then what is committed under ``results_root``."""
    from pher_learner_node.experiments.grid import (
        GridSpec,
        cells,
        epochs_for_budget,
        run_state,
        split_passthrough,
        steps_per_epoch,
    )
    from pher_learner_node.run_folder import finished_epochs

    extra = split_passthrough(grid.compare_args())[1]
    per_epoch, warmup = steps_per_epoch(grid.env_id, extra)
    epochs = epochs_for_budget(grid.env_steps, per_epoch, warmup)
    spec = GridSpec(grid.env_id, grid.modes, grid.seeds, epochs, tuple(extra))
    folder = runs_root / grid.env_id
    lines = [f"# {name}: {grid.env_id}, {grid.env_steps:,} env steps = {epochs} epochs per run, in {folder}"]
    done = 0
    for cell in cells(spec, folder):
        finished = min(finished_epochs(cell.folder), epochs)
        done += finished
        lines.append(f"  {cell.mode:32s} seed {cell.seed}: {finished:4d}/{epochs}  {run_state(cell, epochs).value}")
    total = epochs * len(spec.modes) * len(spec.seeds)
    lines.append(f"  total {done}/{total} epochs ({100.0 * done / total:.1f} %)")
    lines.append(committed_line(grid, epochs, results_root))
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    table = grids(args.best or (ABLATION_BEST if args.status else None))
    unknown = [name for name in args.grids if name not in ORDER]
    if unknown:
        print(f"unknown grid(s) {unknown}; choose from {', '.join(ORDER)}", file=sys.stderr)
        return ExitCode.CONFIG_ERROR
    names = list(args.grids) or ([name for name in ORDER if name in table] if args.print or args.status else [])
    if not names:
        print("name the grid(s) to run, or --print", file=sys.stderr)
        return ExitCode.CONFIG_ERROR
    if "slide-best" in names and "slide-best" not in table:
        print("slide-best needs --best VARIANT (the ablation's best, see docs/results/FetchSlide-v4-ablation)",
              file=sys.stderr)  # fmt: skip
        return ExitCode.CONFIG_ERROR
    if args.interim:
        for name in names:
            try:
                print(f"wrote {export_interim(name, table[name], args.runs_root, args.results_root, args.best)}")
            except ValueError as error:
                print(f"figure6_grids.py: {error}", file=sys.stderr)
                return ExitCode.CONFIG_ERROR
        return 0
    if args.status:
        for name in names:
            if name in table:
                print("\n".join(status_lines(name, table[name], args.runs_root, args.results_root)))
        return 0
    for name in names:
        grid = table[name]
        command = ["python", "scripts/compare.py", *grid.compare_args(args.jobs)]
        if args.print:
            print(f"# {name}: {grid.env_id}, {grid.env_steps:,} env steps x {len(grid.modes)} modes x "
                  f"{len(grid.seeds)} seeds ({grid.purpose})\n{shlex.join(command)}")  # fmt: skip
            continue
        print(f"== {name}: {shlex.join(command)}", flush=True)
        try:
            code = subprocess.call([sys.executable, *command[1:]], cwd=REPOSITORY)
        except KeyboardInterrupt:
            print(f"interrupted; rerun `python scripts/figure6_grids.py {name}` to continue", file=sys.stderr)
            return 130
        if code != 0:
            print(f"{name}: compare.py exited {code}; rerun the same command to continue", file=sys.stderr)
            return code
    return 0


if __name__ == "__main__":
    sys.exit(main())
