#!/usr/bin/env python3
"""The paper's Figure 6 from the committed grids: one panel per task (a script, not a test).

    python scripts/plot_figure6.py                        # the default tasks, docs/results/figure6.png
    python scripts/plot_figure6.py --task docs/results/FetchPush-v4 --task docs/results/FetchSlide-v4 \\
        --window 10 --out /tmp/figure6.png

Each panel is one results folder (``compare.py --results-dir``): every mode in it, the trailing
``--window``-epoch mean of each seed's test success, median and 25-75 % band over seeds
(pher_learner_node/experiments/figure6.py has the maths). Its title gives the budget every seed
reached, the seeds and the β schedule read from the runs' config.yaml. It also prints, per task and
mode, the last window's median [IQR], so the figure's end points can be checked against the tables.
A task whose folder is missing is skipped with a line saying so; a default task with an interim
folder (an unfinished grid) is drawn from it, and its panel's title names it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPOSITORY))

from pher_learner_node.experiments.aggregate import ResultsError  # noqa: E402
from pher_learner_node.experiments.figure6 import plot_figure6, task_panel  # noqa: E402
from pher_learner_node.experiments.grid import RESULTS_ROOT as RESULTS  # noqa: E402
from pher_learner_node.experiments.report import interim_folder  # noqa: E402
from pher_msgs_py.exit_codes import ExitCode  # noqa: E402

DEFAULT_TASKS = (
    RESULTS / "FetchPush-v4",
    RESULTS / "FetchPickAndPlace-v4",
    RESULTS / "FetchSlide-v4",
    RESULTS / "HandManipulateBlock-v1",
)
"""The Figure 6 grids: Push, PickAndPlace, Slide and Hand. A task whose grid is unfinished is drawn from
its ``<folder>-interim`` (``figure6_grids.py --interim``) while that exists."""


def drawn_folder(folder: Path) -> Path:
    """``folder``'s interim sibling when that has runs (the newer curves of an unfinished grid), else
    ``folder``. Only for the default tasks: a ``--task`` folder is drawn as given."""
    interim = interim_folder(folder)
    return interim if (interim / "runs").is_dir() else folder


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", dest="tasks", action="append", type=Path, metavar="RESULTS_DIR",
                        help="a results folder, one panel each, in order (repeatable; default: the four tasks)")  # fmt: skip
    parser.add_argument("--modes", nargs="+", default=None, help="only these modes (default: every mode of a folder)")
    parser.add_argument("--window", type=int, default=10, help="epochs in each trailing mean (default 10)")
    parser.add_argument("--out", type=Path, default=RESULTS / "figure6.png")
    args = parser.parse_args(argv)
    panels = []
    for folder in args.tasks or [drawn_folder(task) for task in DEFAULT_TASKS]:
        if not (folder / "runs").is_dir():
            print(f"{folder}: no runs folder, skipped", file=sys.stderr)
            continue
        try:
            panel = task_panel(folder, args.window, args.modes)
        except ResultsError as error:
            print(f"error: {error}", file=sys.stderr)
            return ExitCode.CONFIG_ERROR
        panels.append(panel)
        print(f"{panel.title}: last {args.window}-epoch mean, median [IQR] over seeds")
        for item in panel.bands:
            print(f"  {item.mode:32s} {item.median[-1]:.2f} [{item.lower[-1]:.2f}, {item.upper[-1]:.2f}]")
    try:
        out = plot_figure6(panels, args.out, args.window, "Figure 6 of the PHER paper, as measured here")
    except ResultsError as error:
        print(f"error: {error}", file=sys.stderr)
        return ExitCode.CONFIG_ERROR
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
