#!/usr/bin/env python3
"""Compare replay modes on one env: a resumable grid of modes x seeds with a fixed env-step budget.

    python scripts/compare.py --env FetchReach-v4 --modes uniform per pher pher_weighted none \\
        --seeds 0 1 2 3 4 --env-steps 10000 -- --cycles 10 --batch-size 256 --torch-threads 1

Everything after ``--`` goes verbatim to every ``pher_learner_node.training.train_local`` run (fixed when
the grid folder is created). Runs live in ``--grid-dir`` (default ``runs/compare/<env>``, not
committed): rerunning the same command skips finished runs and resumes unfinished ones from their
last epoch checkpoint, so an interrupted grid (Ctrl-C, SIGTERM, a crash) loses at most one epoch
per run. After the grid (or with ``--plot-only``, from the committed CSVs alone) it writes to
``--results-dir`` (default ``docs/results/<env>``): ``runs/<mode>/seed<k>/progress.csv`` and
``config.yaml``, ``<env>.png`` (median test success with interquartile band against env steps and
epochs, one line per mode) and ``table.md`` (env steps to 0.5 and 0.9 success, final success,
normalized AUC; see ``pher_learner_node/experiments/aggregate.py`` for the definitions), and prints
the table.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pher_learner_node.config import ReplayMode
from pher_learner_node.experiments.aggregate import ResultsError
from pher_learner_node.experiments.grid import (
    GRID_FILE,
    REPOSITORY,
    RESULTS_ROOT,
    GridError,
    GridSpec,
    epochs_for_budget,
    interrupt_on_sigterm,
    relative_to_repository,
    run_grid,
    split_passthrough,
    steps_per_epoch,
    write_grid_file,
)
from pher_learner_node.experiments.ray_runner import add_executor_arguments, executor_runner
from pher_learner_node.experiments.report import export_runs, figure_title, load_runs, table_heading, write_report
from pher_learner_node.front_door import FrontDoorError, add_env_arguments, check_env_id, check_output_dir
from pher_msgs_py.exit_codes import ExitCode

ALL_MODES = tuple(mode.value for mode in ReplayMode)
DEFAULT_MODES = ("uniform", "per", "pher", "pher_weighted", "none")
"""The default grid: every mode but the hindsight-weighting ablation variants (pher_weighted_*)."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_env_arguments(parser)
    parser.add_argument("--modes", nargs="+", default=list(DEFAULT_MODES), choices=ALL_MODES,
                        help="replay modes (default: %(default)s)")  # fmt: skip
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2], help="seeds (default 0 1 2)")
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--env-steps", type=int, help="env-step budget per run (converted to whole epochs)")
    budget.add_argument("--epochs", type=int, help="epoch budget per run")
    parser.add_argument("--grid-dir", type=Path, help="run folders (default runs/compare/<env>)")
    parser.add_argument("--results-dir", type=Path, help="CSVs, PNG, table (default docs/results/<env>)")
    parser.add_argument("--jobs", type=int, default=1, help="train_local processes at a time (default 1)")
    add_executor_arguments(parser)
    parser.add_argument("--plot-only", action="store_true", help="only regenerate PNG and table from the CSVs "
                        "in --results-dir (no training, no grid folder needed)")  # fmt: skip
    parser.add_argument("--no-export", action="store_true", help="train only; do not copy CSVs or plot")
    parser.add_argument("--thresholds", nargs="+", type=float, default=[0.5, 0.9], help="success levels")
    parser.add_argument("--progress-every", type=float, default=600.0, metavar="SECONDS",
                        help="print the grid's progress (epochs done, rate, time left) this often; 0: never "
                             "(default 600; local runs only)")  # fmt: skip
    return parser


def report(line: str) -> None:
    """A grid's progress lines, flushed (hours apart, to a log file as often as to a terminal)."""
    print(line, flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    own, extra = split_passthrough(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(own)
    grid_dir: Path = args.grid_dir or REPOSITORY / "runs" / "compare" / args.env
    results_dir: Path = args.results_dir or RESULTS_ROOT / args.env
    status = 0
    if not args.progress_every >= 0:
        print(f"compare.py: error: --progress-every must be >= 0 seconds, got {args.progress_every}", file=sys.stderr)
        return ExitCode.CONFIG_ERROR
    try:
        check_env_id(args.env, module=args.env_module)
        if args.env_module:  # every train_local run (here or on a Ray worker) imports it too
            extra = ["--env-module", args.env_module, *extra]
        if not args.plot_only:
            check_output_dir(grid_dir, "--grid-dir")
    except FrontDoorError as error:
        print(f"compare.py: error: {error}", file=sys.stderr)
        return ExitCode.CONFIG_ERROR
    try:
        if not args.plot_only:
            if args.epochs is None and args.env_steps is None:
                print("give --env-steps or --epochs (or --plot-only)", file=sys.stderr)
                return ExitCode.CONFIG_ERROR
            epochs = args.epochs
            if epochs is None:
                per_epoch, warmup = steps_per_epoch(args.env, extra)
                epochs = epochs_for_budget(args.env_steps, per_epoch, warmup)
                print(f"{args.env}: {per_epoch} env steps per epoch -> {epochs} epochs for {args.env_steps} steps")
            spec = GridSpec(args.env, tuple(args.modes), tuple(args.seeds), epochs, tuple(extra))
            interrupt_on_sigterm()
            failed = run_grid(spec, grid_dir, jobs=args.jobs, report=report, runner=executor_runner(args),
                              progress_period_s=args.progress_every)  # fmt: skip
            if failed:
                print(f"{len(failed)} run(s) failed: {[(c.mode, c.seed) for c in failed]}", file=sys.stderr)
                status = 1
            if args.no_export:
                return status
            export_runs(grid_dir, results_dir, args.modes, epochs)
            write_grid_file(results_dir / GRID_FILE, spec)  # what was exported, not the grid folder's union
            command = "python scripts/compare.py " + shlex.join(sys.argv[1:] if argv is None else list(argv))
            (results_dir / "command.txt").write_text(command + "\n")
        curves = load_runs(results_dir, args.modes)
        label, header = args.env, (f"# {args.env}\n\nRegenerate: `python scripts/compare.py --env {args.env} "
                                   f"--results-dir {relative_to_repository(results_dir)} --plot-only`\n\n")  # fmt: skip
        kept = table_heading(results_dir) if args.plot_only else None
        if kept is not None:  # a replot keeps the folder's own heading (e.g. an interim grid's)
            label, header = kept
        png, table = write_report(curves, results_dir, figure_title(label), f"{args.env}.png", args.thresholds, header)
    except (GridError, ResultsError) as error:
        print(f"compare.py: {error}", file=sys.stderr)
        return ExitCode.CONFIG_ERROR
    except KeyboardInterrupt:
        print("interrupted; rerun the same command to continue the grid", file=sys.stderr)
        return 130
    print(table, end="")
    print(f"wrote {png} and {results_dir / 'table.md'}")
    return status


if __name__ == "__main__":
    sys.exit(main())
