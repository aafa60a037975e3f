#!/usr/bin/env python3
"""Config search on one env: which train_local config reaches a test-success target in the fewest
env steps, and which the fastest in wall-clock.

    python scripts/config_search.py --env FetchPush-v4 --mode pher --seeds 0 --target 0.9 \\
        --max-env-steps 200000 --jobs 2 -- --torch-threads 1

Every candidate x seed is a train_local run, stopped at the first epoch whose test success reaches
``--target`` (or at the cap). Candidates are ``NAME=ARGS`` (``--candidate 'batch512=--batch-size
512'``), by default the built-in FetchPush set below. Everything after ``--`` goes to every run.
The search is resumable like compare.py (``runs/search/<env>`` by default; rerun the same command).
``--reuse NAME:SEED=RUN_FOLDER`` takes an existing run (e.g. the compare.py grid's
``runs/compare/FetchPush-v4/pher/seed0``) as that candidate's seed after checking its config.
Afterwards it writes to ``--results-dir`` (default ``docs/results/<env>-search``) the CSVs,
``search.png`` (success against env steps and against wall-clock), ``table.md`` and ``command.txt``,
and prints the table and the two winners. ``--plot-only`` redoes the figure and table from the
committed CSVs.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPOSITORY))

from pher_learner_node.experiments.aggregate import ResultsError, group_by_mode  # noqa: E402
from pher_learner_node.experiments.figures import plot_search  # noqa: E402
from pher_learner_node.experiments.grid import (  # noqa: E402
    RESULTS_ROOT,
    GridError,
    epochs_for_budget,
    interrupt_on_sigterm,
    relative_to_repository,
    split_passthrough,
    steps_per_epoch,
)
from pher_learner_node.experiments.ray_runner import add_executor_arguments, executor_runner  # noqa: E402
from pher_learner_node.experiments.report import export_runs, load_runs  # noqa: E402
from pher_learner_node.experiments.search import (  # noqa: E402
    SEARCH_FILE,
    Candidate,
    SearchSpec,
    best,
    check_or_write_search_file,
    format_search_table,
    reuse_run,
    run_search,
    summarize_candidate,
)
from pher_learner_node.front_door import FrontDoorError, add_env_arguments, check_env_id, check_output_dir  # noqa: E402
from pher_msgs_py.exit_codes import ExitCode  # noqa: E402

FETCH_PUSH_CANDIDATES = (
    "default=",
    "updates40=--updates-per-cycle 40",
    "batch512-updates40=--batch-size 512 --updates-per-cycle 40",
    "batch256=--batch-size 256",
    "updates10=--updates-per-cycle 10",
)
"""The defaults (3x256, batch 1024, 4 envs, 20 updates per 200 env steps); twice the updates per env
step; the same samples per env step in twice as many smaller updates; a quarter of the update cost
(batch 256); half the updates."""


def parse_candidate(text: str) -> Candidate:
    name, separator, args = text.partition("=")
    if not separator:
        raise argparse.ArgumentTypeError(f"candidate {text!r} must be NAME=ARGS (ARGS may be empty)")
    try:
        return Candidate(name.strip(), tuple(shlex.split(args)))
    except GridError as error:
        raise argparse.ArgumentTypeError(str(error)) from error


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_env_arguments(parser)
    parser.add_argument("--mode", default="pher", help="replay mode of every run (default pher)")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0], help="seeds (default 0)")
    parser.add_argument("--target", type=float, default=0.9, help="test success that stops a run (default 0.9)")
    parser.add_argument("--max-env-steps", type=int, default=200_000, help="cap per run (default 200000)")
    parser.add_argument("--candidate", action="append", type=parse_candidate, dest="candidates",
                        help="NAME=ARGS, repeatable (default: the built-in FetchPush set)")  # fmt: skip
    parser.add_argument("--reuse", action="append", default=[], metavar="NAME:SEED=FOLDER",
                        help="take an existing run folder as a candidate's seed")  # fmt: skip
    parser.add_argument("--search-dir", type=Path, help="run folders (default runs/search/<env>)")
    parser.add_argument("--results-dir", type=Path, help="CSVs, PNG, table (default docs/results/<env>-search)")
    parser.add_argument("--jobs", type=int, default=1, help="train_local processes at a time (default 1)")
    add_executor_arguments(parser)
    parser.add_argument("--plot-only", action="store_true", help="only redo PNG and table from --results-dir")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    items = list(sys.argv[1:] if argv is None else argv)
    own, extra = split_passthrough(items)
    args = build_parser().parse_args(own)
    candidates: list[Candidate] = args.candidates or [parse_candidate(text) for text in FETCH_PUSH_CANDIDATES]
    search_dir: Path = args.search_dir or REPOSITORY / "runs" / "search" / args.env
    results_dir: Path = args.results_dir or RESULTS_ROOT / f"{args.env}-search"
    try:
        check_env_id(args.env, module=args.env_module)
        if args.env_module:  # every train_local run (here or on a Ray worker) imports it too
            extra = ["--env-module", args.env_module, *extra]
        if not args.plot_only:
            check_output_dir(search_dir, "--search-dir")
    except FrontDoorError as error:
        print(f"config_search.py: error: {error}", file=sys.stderr)
        return ExitCode.CONFIG_ERROR
    try:
        if not args.plot_only:
            per_epoch, warmup = steps_per_epoch(args.env, extra)
            epochs = epochs_for_budget(args.max_env_steps, per_epoch, warmup)
            spec = SearchSpec(args.env, args.mode, tuple(args.seeds), args.target, epochs, tuple(candidates),
                              tuple(extra))  # fmt: skip
            check_or_write_search_file(spec, search_dir)
            by_name = {candidate.name: candidate for candidate in candidates}
            for text in args.reuse:
                head, _, folder = text.partition("=")
                name, _, seed = head.partition(":")
                if name not in by_name or not seed.isdigit() or not folder:
                    raise GridError(f"--reuse {text!r}: want NAME:SEED=FOLDER with NAME one of {sorted(by_name)}")
                if not (search_dir / name / f"seed{seed}" / "progress.csv").exists():
                    print(f"reusing {folder} as {name} seed {seed}")
                    reuse_run(spec, by_name[name], int(seed), Path(folder), search_dir)
            interrupt_on_sigterm()
            failed = run_search(spec, search_dir, jobs=args.jobs, runner=executor_runner(args))
            if failed:
                print(f"{len(failed)} run(s) failed: {[job.label for job in failed]}", file=sys.stderr)
                return ExitCode.FAILURE
            _export(search_dir, results_dir, [c.name for c in candidates], items)
        return _report(results_dir)
    except (GridError, ResultsError) as error:
        print(f"config_search.py: {error}", file=sys.stderr)
        return ExitCode.CONFIG_ERROR
    except KeyboardInterrupt:
        print("interrupted; rerun the same command to continue the search", file=sys.stderr)
        return 130


def _export(search_dir: Path, results_dir: Path, names: Sequence[str], argv: Sequence[str]) -> None:
    export_runs(search_dir, results_dir, names)
    (results_dir / SEARCH_FILE).write_text((search_dir / SEARCH_FILE).read_text())
    (results_dir / "command.txt").write_text("python scripts/config_search.py " + shlex.join(argv) + "\n")


def _report(results_dir: Path) -> int:
    import yaml

    recorded = yaml.safe_load((results_dir / SEARCH_FILE).read_text())
    arguments: dict[str, list[str]] = recorded["candidates"]
    target = float(recorded["target"])
    curves = group_by_mode(load_runs(results_dir, list(arguments)))
    if not curves:
        raise ResultsError(f"no finished epoch under {results_dir / 'runs'}")
    results = [summarize_candidate(name, runs, target) for name, runs in curves.items()]
    table = format_search_table(results, arguments, target)
    by_steps, by_wall = best(results)
    verdict = (f"fewest env steps to {target:g}: {by_steps.name}; fastest wall-clock: {by_wall.name}\n"
               if by_steps is not None and by_wall is not None else f"no config reached {target:g}\n")  # fmt: skip
    header = (f"# {recorded['env_id']} config search ({recorded['mode']}, target {target:g})\n\n"
              f"Regenerate: `python scripts/config_search.py --env {recorded['env_id']} --results-dir "
              f"{relative_to_repository(results_dir)} --plot-only`\n\n")  # fmt: skip
    (results_dir / "table.md").write_text(header + table + "\n" + verdict)
    png = plot_search(curves, results_dir / "search.png",
                      f"{recorded['env_id']} config search: {recorded['mode']}, runs stop at {target:g}", target)  # fmt: skip
    print(table + verdict, end="")
    print(f"wrote {png} and {results_dir / 'table.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
