#!/usr/bin/env python3
"""Read a committed grid at fixed budgets (a script that prints tables, not a test).

    python scripts/milestones.py --results-dir docs/results/FetchPickAndPlace-v4
    python scripts/milestones.py --results-dir docs/results/FetchPush-v4 --at 100000 200000 300000 --window 5

Prints, from the committed CSVs alone (pher_learner_node/experiments/milestones.py has the maths):
median [IQR] over seeds of each seed's test success averaged over the ``--window`` epochs ending at
each budget; for each pair of modes on how many seeds A is above / below / tied with B there; the
env steps at which each seed first reaches 0.5 and 0.9; and the learner's Q / TD statistics over
the last ``--window`` epochs (median over seeds).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pher_learner_node.experiments.aggregate import ResultsError, group_by_mode
from pher_learner_node.experiments.milestones import (
    crossings_table,
    final_statistics,
    lead_table,
    milestone_table,
)
from pher_learner_node.experiments.report import load_runs
from pher_msgs_py.exit_codes import ExitCode


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--results-dir", type=Path, required=True)
    parser.add_argument("--modes", nargs="+", default=None, help="in this order (default: all, alphabetical)")
    parser.add_argument("--at", nargs="+", type=float, default=None,
                        help="env-step budgets (default: 5 evenly spaced up to the shortest run)")  # fmt: skip
    parser.add_argument("--window", type=int, default=5, help="epochs averaged per budget (default 5)")
    parser.add_argument("--thresholds", nargs="+", type=float, default=[0.5, 0.9])
    args = parser.parse_args()
    try:
        curves = group_by_mode(load_runs(args.results_dir, args.modes))
        if not curves:
            raise ResultsError(f"{args.results_dir}: no runs")
        end = min(float(run.env_steps[-1]) for runs in curves.values() for run in runs)
        budgets = args.at or [round(end * k / 5) for k in range(1, 6)]
        print(f"{args.results_dir}: test success, mean of the {args.window} epochs ending at each budget, "
              f"median [IQR] over seeds\n")  # fmt: skip
        print(milestone_table(curves, budgets, args.window), end="\n\n")
        print("seeds where A is above / below / tied with B (same budgets and windows)\n")
        print(lead_table(curves, budgets, args.window), end="\n\n")
        print(crossings_table(curves, args.thresholds), end="\n\n")
        print(f"learner statistics over the last {args.window} epochs, median over seeds\n")
        print("| mode | mean Q | mean abs TD | critic loss |\n|---|---|---|---|")
        for mode, runs in curves.items():
            stats = [final_statistics(args.results_dir / "runs" / mode / f"seed{run.seed}" / "progress.csv",
                                      args.window) for run in runs]  # fmt: skip
            values = [float(np.median([s[name] for s in stats])) for name in ("mean_q", "mean_abs_td", "critic_loss")]
            print(f"| {mode} | {values[0]:.2f} | {values[1]:.3f} | {values[2]:.4f} |")
    except ResultsError as error:
        print(f"milestones.py: error: {error}", file=sys.stderr)
        return ExitCode.CONFIG_ERROR
    return 0


if __name__ == "__main__":
    sys.exit(main())
