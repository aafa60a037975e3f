#!/usr/bin/env python3
"""The learner's statistics of a committed grid, per mode, against env steps (a script, not a test).

    python scripts/plot_learner_stats.py --results-dir docs/results/FetchSlide-v4
    python scripts/plot_learner_stats.py --results-dir docs/results/HandManipulateBlock-v1 \\
        --statistics test_success train_success mean_q mean_abs_td --window 5
    python scripts/plot_learner_stats.py --grid-dir runs/figure6/HandManipulateBlock-v1 --out /tmp/hand.png

One panel per ``progress.csv`` column (default: test success, mean Q, mean |δ|, critic loss): each
seed's trailing ``--window``-epoch mean, median and 25-75 % band over seeds per mode
(pher_learner_node/experiments/learner_stats.py says what each column is and how to read it).
``--grid-dir`` reads a grid folder instead (compare.py's ``--grid-dir``: runs still training, each
cut to the shortest). Writes ``learner_stats.png`` in the folder read unless ``--out`` says otherwise, and prints each mode's
last-window median [IQR] per column, so the figure's end points can be checked.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPOSITORY))

from pher_learner_node.experiments.aggregate import ResultsError  # noqa: E402
from pher_learner_node.experiments.learner_stats import (  # noqa: E402
    DEFAULT_STATISTICS,
    Statistic,
    plot_learner_stats,
    runs_root,
    stat_bands,
)
from pher_msgs_py.exit_codes import ExitCode  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--results-dir", type=Path, help="a compare.py results folder (committed runs)")
    source.add_argument("--grid-dir", type=Path, help="a compare.py grid folder (runs still training)")
    parser.add_argument("--statistics", nargs="+", choices=[s.value for s in Statistic],
                        default=[s.value for s in DEFAULT_STATISTICS], help="columns, one panel each")  # fmt: skip
    parser.add_argument("--modes", nargs="+", default=None, help="only these modes (default: all)")
    parser.add_argument("--window", type=int, default=10, help="epochs in each trailing mean (default 10)")
    parser.add_argument("--out", type=Path, default=None, help="default: RESULTS_DIR/learner_stats.png")
    args = parser.parse_args(argv)
    statistics = [Statistic(value) for value in args.statistics]
    try:
        root = runs_root(args.results_dir, args.grid_dir)
        for statistic in statistics:
            print(f"{statistic.value}: last {args.window}-epoch mean, median [IQR] over seeds")
            for item in stat_bands(root, statistic, args.window, args.modes):
                print(f"  {item.mode:32s} {item.median[-1]:9.4f} [{item.lower[-1]:.4f}, {item.upper[-1]:.4f}]"
                      f"  at {item.env_steps[-1]:,.0f} env steps, {item.seeds} seeds")  # fmt: skip
        out = plot_learner_stats(root, args.out or (args.results_dir or args.grid_dir) / "learner_stats.png",
                                 args.window, statistics, args.modes)  # fmt: skip
    except ResultsError as error:
        print(f"error: {error}", file=sys.stderr)
        return ExitCode.CONFIG_ERROR
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
