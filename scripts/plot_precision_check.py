#!/usr/bin/env python3
"""The learning check of ``ddpg.matmul_precision`` as a figure: the committed fp32 FetchPush ``pher`` grid
and the bf16 one, median test success with IQR bands, from their committed CSVs alone.

    python scripts/plot_precision_check.py     # writes docs/results/FetchPush-v4-bf16/fp32_vs_bf16.png
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPOSITORY))

from pher_learner_node.experiments.aggregate import band, read_run_csv  # noqa: E402
from pher_learner_node.experiments.figures import plot_bands  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--mode", default="pher")
    parser.add_argument("--reference", type=Path, default=REPOSITORY / "docs/results/FetchPush-v4", help="fp32 results")
    parser.add_argument("--candidate", type=Path, default=REPOSITORY / "docs/results/FetchPush-v4-bf16", help="bf16")
    parser.add_argument("--out", type=Path, default=None, help="PNG (default: CANDIDATE/fp32_vs_bf16.png)")
    args = parser.parse_args()
    bands = []
    for label, folder in ((f"{args.mode} fp32", args.reference), (f"{args.mode} bf16", args.candidate)):
        runs = sorted((folder / "runs" / args.mode).glob("seed*/progress.csv"))
        if not runs:
            print(f"plot_precision_check.py: error: no {args.mode} runs under {folder}", file=sys.stderr)
            return 2
        bands.append(band([read_run_csv(path, label, int(path.parent.name[4:])) for path in runs]))
    out = args.out or args.candidate / "fp32_vs_bf16.png"
    plot_bands(bands, out, f"FetchPush-v4 {args.mode}: fp32 vs bf16 update (ddpg.matmul_precision)")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
