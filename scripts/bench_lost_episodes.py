#!/usr/bin/env python3
"""Measurement (not a test): the training episodes the sims closed in a run_stack run against those the learner
stored, i.e. what was acted and never learned from.

    python scripts/bench_lost_episodes.py                                   # FetchReach-v4, 1 epoch, 2 sims packed
    python scripts/bench_lost_episodes.py --runs 3 --baseline-root /path/to/older/checkout

This process subscribes to the packed sims' step batch before run_stack starts, counts every closing training
record per sim, and prints them beside the learner's stored and dropped episodes (``progress.csv``,
``summary.json``). ``--baseline-root`` runs an older checkout's run_stack too, the runs alternated. A few
episodes more than stored are expected: those already started when the learner stored its last one.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

REPOSITORY = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPOSITORY))

from pher_learner_node.stack.supervisor import die_with_parent  # noqa: E402
from pher_msgs_py.ros_env import ensure_ros_isolation  # noqa: E402

if TYPE_CHECKING:
    from rclpy.node import Node

BATCH_ID = "{prefix}_b0"


def run_once(code_root: Path, out: Path, env_id: str, epochs: int, node: Node) -> dict[str, object]:
    """One run_stack run of ``code_root``, counted from this process's subscription (see the module docstring)."""
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64MultiArray

    from pher_msgs_py import batch
    from pher_msgs_py.qos_profiles import STEP_QOS
    from pher_msgs_py.topics import step_batch_topic
    from pher_sim_node.envs import default_sim_id

    closed: dict[str, int] = {}

    def on_batch(raw: bytes) -> None:
        for sim_id, record in batch.decode_steps(deserialize_message(raw, Float64MultiArray)):
            if record.done:
                closed[sim_id] = closed.get(sim_id, 0) + 1

    prefix = default_sim_id(env_id).rsplit("_", 1)[0]
    subscription = node.create_subscription(
        Float64MultiArray, step_batch_topic(BATCH_ID.format(prefix=prefix)), on_batch, STEP_QOS, raw=True
    )
    argv = [sys.executable, str(code_root / "scripts" / "run_stack.py"), "--env", env_id, "--epochs", str(epochs),
            "--num-sims", "2", "--envs-per-process", "2", "--out", str(out), "--no-progress", "--no-plot"]  # fmt: skip
    import rclpy

    with open(out.parent / f"{out.name}.log", "wb") as log:
        stack = subprocess.Popen(argv, cwd=code_root, stdout=log, stderr=subprocess.STDOUT,
                                 preexec_fn=die_with_parent(os.getpid()))  # fmt: skip
        while stack.poll() is None:
            rclpy.spin_once(node, timeout_sec=0.1)
    node.destroy_subscription(subscription)
    if stack.returncode != 0:
        raise SystemExit(f"bench_lost_episodes.py: run_stack of {code_root} exited {stack.returncode} ({out}.log)")
    rows = list(csv.DictReader((out / "progress.csv").read_text().splitlines()))
    summary = json.loads((out / "summary.json").read_text())
    return {"closed": sum(closed.values()), "per_sim": dict(sorted(closed.items())),
            "stored": int(rows[-1]["episodes"]), "dropped": int(summary["dropped_episodes"])}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="FetchReach-v4")
    parser.add_argument("--epochs", type=int, default=1)
    parser.add_argument("--runs", type=int, default=1, help="runs per checkout (alternated)")
    parser.add_argument("--baseline-root", type=Path, default=None, help="an older checkout to run beside this one")
    args = parser.parse_args(argv)
    if args.epochs < 1 or args.runs < 1:
        parser.error("--epochs and --runs must be >= 1")
    roots = [REPOSITORY] + ([args.baseline_root.resolve()] if args.baseline_root else [])
    for root in roots:
        if not (root / "scripts" / "run_stack.py").is_file():
            parser.error(f"{root} has no scripts/run_stack.py")
    ensure_ros_isolation()
    import rclpy
    from rclpy.utilities import try_shutdown

    rclpy.init()
    node = rclpy.create_node("bench_lost_episodes")
    print(
        "| checkout | run | training episodes the sims closed (per sim) | stored by the learner | dropped | not learned from |"
    )
    print("|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory(prefix="bench_lost_") as scratch:
        for run in range(args.runs):
            for index, root in enumerate(roots):
                result = run_once(root, Path(scratch) / f"run{run}_{index}", args.env, args.epochs, node)
                lost = int(result["closed"]) - int(result["stored"])  # type: ignore[call-overload]
                print(f"| {'this' if index == 0 else 'baseline'} ({root.name}) | {run} | {result['closed']} "
                      f"{result['per_sim']} | {result['stored']} | {result['dropped']} | {lost} |", flush=True)  # fmt: skip
    node.destroy_node()
    try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
