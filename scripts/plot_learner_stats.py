#!/usr/bin/env python3
"""The learner's statistics of a committed grid, per mode, against env steps (a script, not a test).

    python scripts/plot_learner_stats.py --results-dir docs/results/FetchSlide-v4
    python scripts/plot_learner_stats.py --results-dir docs/results/HandManipulateBlock-v1 \\
        --statistics test_success train_success mean_q mean_abs_td --window 5

One panel per ``progress.csv`` column (default: test success, mean Q, mean |δ|, critic loss): each
seed's trailing ``--window``-epoch mean, median and 25-75 % band over seeds per mode
(pher_learner_node/experiments/learner_stats.py says what each column is and how to read it).
Writes ``<results-dir>/learner_stats.png`` unless ``--out`` says otherwise, and prints each mode's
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
    stat_bands,
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--results-dir", type=Path, required=True, help="a compare.py results folder")
    parser.add_argument("--statistics", nargs="+", choices=[s.value for s in Statistic],
                        default=[s.value for s in DEFAULT_STATISTICS], help="columns, one panel each")  # fmt: skip
    parser.add_argument("--modes", nargs="+", default=None, help="only these modes (default: all)")
    parser.add_argument("--window", type=int, default=10, help="epochs in each trailing mean (default 10)")
    parser.add_argument("--out", type=Path, default=None, help="default: RESULTS_DIR/learner_stats.png")
    args = parser.parse_args(argv)
    statistics = [Statistic(value) for value in args.statistics]
    try:
        for statistic in statistics:
            print(f"{statistic.value}: last {args.window}-epoch mean, median [IQR] over seeds")
            for item in stat_bands(args.results_dir, statistic, args.window, args.modes):
                print(f"  {item.mode:32s} {item.median[-1]:9.4f} [{item.lower[-1]:.4f}, {item.upper[-1]:.4f}]"
                      f"  at {item.env_steps[-1]:,.0f} env steps, {item.seeds} seeds")  # fmt: skip
        out = plot_learner_stats(args.results_dir, args.out or args.results_dir / "learner_stats.png",
                                 args.window, statistics, args.modes)  # fmt: skip
    except ResultsError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
