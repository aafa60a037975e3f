#!/usr/bin/env python3
"""The precision and update-path learning checks as a figure and a table: the committed fp32 FetchPush ``pher`` grid
against one or more candidate grids (bf16, the fused path, overlapped updates), median test success
with IQR bands, and per seed: env steps to 0.9 by the window's last epoch, the mean test success over a window
of epochs (51-60 by default) and the test success at the window's last epoch, all from the committed CSVs alone,
so that runs of different lengths are read at the same budget.

    python scripts/plot_precision_check.py     # writes docs/results/FetchPush-v4-bf16/fp32_vs_bf16.png
    python scripts/plot_precision_check.py --candidate docs/results/FetchPush-v4-bf16-fused \\
        --out docs/results/FetchPush-v4-bf16-fused/fp32_vs_fused.png

It compares any learning check with the same layout (``<folder>/runs/<mode>/seed<k>/progress.csv``), e.g. the
stack's 50-epoch runs with the sims packed against those with a process per sim (``--late-epochs 41 50``):

    python scripts/plot_precision_check.py --reference-label "in process (committed grid)" \\
        --candidate docs/results/run_stack_default --candidate docs/results/run_stack_packed \\
        --late-epochs 41 50 --out docs/results/run_stack_packed/packed_vs_default.png
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

REPOSITORY = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPOSITORY))

from pher_learner_node.experiments.aggregate import RunCurve, band, read_run_csv  # noqa: E402
from pher_learner_node.experiments.figures import plot_bands  # noqa: E402
from pher_msgs_py.exit_codes import ExitCode  # noqa: E402

TARGET = 0.9
LATE_EPOCHS = (51, 60)
"""The default window of the late mean: the last 10 epochs of the 60-epoch (300k env steps) FetchPush grids."""


def steps_to(curve: RunCurve, target: float, last_epoch: int) -> str:
    """Env steps at the first epoch <= ``last_epoch`` whose test success is >= ``target``; "never" if none."""
    hits = np.flatnonzero((curve.test_success >= target) & (curve.epoch <= last_epoch))
    return f"{curve.env_steps[hits[0]] / 1000:.0f}k" if hits.size else "never"


def late_mean(curve: RunCurve, window: tuple[int, int] = LATE_EPOCHS) -> float:
    late = (curve.epoch >= window[0]) & (curve.epoch <= window[1])
    return float(curve.test_success[late].mean()) if late.any() else float("nan")


def success_at(curve: RunCurve, epoch: int) -> float:
    """Test success at ``epoch`` (the window's last), or at the run's last epoch if it ended before."""
    hits = np.flatnonzero(curve.epoch == epoch)
    return float(curve.test_success[hits[0]] if hits.size else curve.test_success[-1])


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--mode", default="pher")
    parser.add_argument("--reference", type=Path, default=REPOSITORY / "docs/results/FetchPush-v4", help="fp32 results")
    parser.add_argument("--candidate", type=Path, action="append", default=None,
                        help="a candidate grid's results folder (repeatable; default: docs/results/FetchPush-v4-bf16)")  # fmt: skip
    parser.add_argument("--reference-label", default="fp32 (committed grid)")
    parser.add_argument("--late-epochs", nargs=2, type=int, default=list(LATE_EPOCHS), metavar=("FIRST", "LAST"),
                        help=f"the epochs of the late mean (default {LATE_EPOCHS[0]} {LATE_EPOCHS[1]})")  # fmt: skip
    parser.add_argument("--out", type=Path, default=None, help="PNG (default: <first candidate>/fp32_vs_bf16.png)")
    args = parser.parse_args(argv)
    window = (args.late_epochs[0], args.late_epochs[1])
    if window[0] > window[1] or window[0] < 1:
        parser.error(f"--late-epochs {window[0]} {window[1]}: give FIRST <= LAST, both >= 1")
    candidates: list[Path] = args.candidate or [REPOSITORY / "docs/results/FetchPush-v4-bf16"]
    folders = [(args.reference_label, args.reference)] + [(folder.name, folder) for folder in candidates]
    bands = []
    print(f"| {args.mode} | env steps to {TARGET} by epoch {window[1]}, per seed | mean test success, epochs {window[0]}-"
          f"{window[1]}, per seed (mean) | epoch {window[1]}, per seed |")  # fmt: skip
    print("|---|---|---|---|")
    for label, folder in folders:
        runs = sorted((folder / "runs" / args.mode).glob("seed*/progress.csv"))
        if not runs:
            print(f"plot_precision_check.py: error: no {args.mode} runs under {folder}", file=sys.stderr)
            return ExitCode.CONFIG_ERROR
        curves = [read_run_csv(path, label, int(path.parent.name[4:])) for path in runs]
        late = [late_mean(curve, window) for curve in curves]
        print(f"| {label} | {', '.join(steps_to(c, TARGET, window[1]) for c in curves)} | "
              f"{', '.join(f'{v:.2f}' for v in late)} ({np.mean(late):.2f}) | "
              f"{', '.join(f'{success_at(c, window[1]):.1f}' for c in curves)} |")  # fmt: skip
        bands.append(band(curves))
    out = args.out or candidates[0] / "fp32_vs_bf16.png"
    names = " vs ".join(label for label, _ in folders)
    plot_bands(bands, out, f"FetchPush-v4 {args.mode}: {names}")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
