#!/usr/bin/env python3
"""Print the README's table of the PHER paper's claims from the committed grids (no training).

    python scripts/claims_table.py                      # the markdown table the README holds
    python scripts/claims_table.py --results-root docs/results

One row per claim. Every number is computed from ``<grid>/runs/<mode>/seed<k>/progress.csv`` and each run's
``config.yaml``; the verdicts and caveats are the text below, stated beside the numbers they rest on.

Each mode's cell holds one metric, defined once:

* **steps to 0.9**: per seed, the env steps at the end of the first epoch whose test success is >= 0.9;
  the median over seeds (``—`` when the median seed never gets there), and ``(k/n)`` the seeds that did;
* **last 10 %**: per seed, the mean test success over the last ``ceil(E / 10)`` of the ``E`` epochs that
  every seed of the mode finished; median [25 %, 75 %] over seeds.

The β column is read from the runs' configs: ``replay.beta0`` annealed linearly to 1 over
``replay.beta_annealing_updates`` learner updates, and the env steps by which the CSV shows that many updates.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pher_learner_node.experiments.aggregate import ResultsError, RunCurve, common_length, first_crossing
from pher_learner_node.experiments.report import load_runs
from pher_msgs_py.exit_codes import ExitCode

MODES = ("uniform", "pher", "pher_weighted")
"""The table's mode columns: HER, PHER and the paper's proposed fix (hindsight rows weighted too)."""
THRESHOLD = 0.9


@dataclass(frozen=True)
class Claim:
    """One claim of the paper, the committed grid that tests it, and what the numbers say."""

    task: str
    claim: str
    grid: str
    """Folder under the results root, and (lower-cased, dots dropped) its section's anchor in docs/results."""
    verdict: str
    caveat: str


CLAIMS = (
    Claim(
        "Push",
        "PHER more sample-efficient than HER",
        "FetchPush-v4",
        "holds",
        "β0 0.4 (the stack's default), not the paper's 0",
    ),
    Claim(
        "PickAndPlace",
        "PHER faster, ends higher",
        "FetchPickAndPlace-v4",
        "undecided at 500k",
        "`pher` ahead at 200-300k, level by 400k; a config search is under way",
    ),
    Claim(
        "Slide",
        "PHER worse than HER; `pher_weighted` fixes it",
        "FetchSlide-v4",
        "holds; fix holds",
        "`pher` below `uniform` on 3/3 seeds from 500k on",
    ),
    Claim(
        "Hand",
        "PHER worse than HER",
        "HandManipulateBlock-v1",
        "undecided at 1M",
        "nothing learns Hand by 1M; HER needs ~13M+ steps for 0.2",
    ),
)
"""The table's rows (the fix's variant normalised per tree is printed below the table: it is Slide-only)."""
EXTRA_MODE = "pher_weighted_per_tree"


def _steps(value: float) -> str:
    """``190k`` / ``1.2M`` / ``—`` for never."""
    if not math.isfinite(value):
        return "—"
    if value >= 1_000_000 and value % 100_000 == 0:
        return f"{value / 1_000_000:g}M"
    return f"{value / 1000:,.0f}k" if value % 1000 == 0 else f"{value:,.0f}"


def steps_to_threshold(curves: list[RunCurve], threshold: float = THRESHOLD) -> str:
    """Median over seeds of the env steps to ``threshold`` and the seeds that reached it: ``190k (3/3)``."""
    length = common_length(curves)
    hits = [first_crossing(c.env_steps[:length], c.test_success[:length], threshold) for c in curves]
    reached = sum(math.isfinite(h) for h in hits)
    return f"{_steps(float(np.median(hits)))} ({reached}/{len(hits)})"


def last_tenth(curves: list[RunCurve]) -> str:
    """Median [IQR] over seeds of each seed's mean test success over the last ``ceil(E/10)`` common epochs."""
    length = common_length(curves)
    window = max(1, math.ceil(length / 10))
    means = [float(np.mean(c.test_success[length - window : length])) for c in curves]
    lower, median, upper = np.percentile(means, [25.0, 50.0, 75.0])
    return f"{median:.2f} [{lower:.2f}, {upper:.2f}]"


def cell(curves: list[RunCurve]) -> str:
    """One mode's entry: steps to 0.9, then the last-10 % success."""
    if not curves:
        return "not run"
    return f"{steps_to_threshold(curves)}; {last_tenth(curves)}"


def _config(results_dir: Path) -> dict[str, dict[str, object]]:
    path = next(iter(sorted(results_dir.glob("runs/*/seed*/config.yaml"))), None)
    if path is None:
        raise ResultsError(f"{results_dir}: no runs/<mode>/seed<k>/config.yaml")
    with open(path) as handle:
        loaded: dict[str, dict[str, object]] = yaml.safe_load(handle)
    return loaded


def beta_schedule(results_dir: Path) -> str:
    """``0 → 1 by 500k`` (β0, annealed to 1 by that many env steps) from a run's config and CSV (the env steps at which the updates reach the span)."""
    replay = _config(results_dir)["replay"]
    beta0 = float(str(replay["beta0"]))
    span = int(str(replay["beta_annealing_updates"]))
    csv_path = next(iter(sorted(results_dir.glob("runs/*/seed*/progress.csv"))))
    rows = np.genfromtxt(csv_path, delimiter=",", names=True)
    reached = np.flatnonzero(rows["updates"] >= span)
    at = _steps(float(rows["env_steps"][reached[0]])) if reached.size else "never"
    return f"{beta0:g} → 1 by {at}"


def budget(curves: list[RunCurve]) -> str:
    """``3 × 300k``: seeds per mode × env steps of the runs' common epochs."""
    per_mode: dict[str, list[RunCurve]] = {}
    for curve in curves:
        per_mode.setdefault(curve.mode, []).append(curve)
    seeds = min(len(v) for v in per_mode.values())
    steps = min(float(c.env_steps[common_length(v) - 1]) for v in per_mode.values() for c in v)
    return f"{seeds} × {_steps(steps)}"


def _anchor(grid: str) -> str:
    return grid.lower().replace(".", "")


def claims_table(results_root: Path) -> str:
    """The markdown table, one row per claim in :data:`CLAIMS`, and a note per extra mode found in a grid."""
    header = ["claim", "seeds × env steps", "β", *(f"`{m}`" for m in MODES), "verdict", "caveat"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    notes = []
    for claim in CLAIMS:
        results_dir = results_root / claim.grid
        curves = load_runs(results_dir)
        by_mode = {mode: [c for c in curves if c.mode == mode] for mode in {c.mode for c in curves}}
        row = [
            f"[{claim.task}](docs/results/README.md#{_anchor(claim.grid)}): {claim.claim}",
            budget(curves),
            beta_schedule(results_dir),
            *(cell(by_mode.get(mode, [])) for mode in MODES),
            claim.verdict,
            claim.caveat,
        ]
        lines.append("| " + " | ".join(row) + " |")
        if EXTRA_MODE in by_mode:
            notes.append(
                f"{claim.task}, `{EXTRA_MODE}` (the fix with its IS weights normalised per tree): "
                f"{cell(by_mode[EXTRA_MODE])}."
            )
    return "\n".join(lines) + ("\n\n" + " ".join(notes) if notes else "")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--results-root", type=Path, default=Path(__file__).resolve().parents[1] / "docs" / "results")
    args = parser.parse_args(argv)
    try:
        print(claims_table(args.results_root))
    except ResultsError as error:
        print(f"claims_table: {error}", file=sys.stderr)
        return ExitCode.CONFIG_ERROR
    return 0


if __name__ == "__main__":
    sys.exit(main())
