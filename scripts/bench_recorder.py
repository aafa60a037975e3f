"""Cost of one ``BagRecorderCore.write`` (the recorder's per-message work), in-process, on real files.

    python scripts/bench_recorder.py [--messages 5000]

Writes FetchPush-sized step records (25 + 3 + 3 + 4 + 4 values, labelled) and joint commands, as rclpy
serializes them, into a temporary directory with the default chunking (1 MB, 1 s), and prints the mean
cost per message of each kind (after each topic's first message, which registers the topic and is
printed apart) and the cost of closing the split.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from rclpy.serialization import serialize_message

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pher_msgs_py import JointCommand, StepRecord
from pher_msgs_py.bag import BagRecorderCore
from pher_msgs_py.bag.recorder import STEP_TYPE
from pher_msgs_py.ros_messages import to_msg


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--messages", type=int, default=5000)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    step = serialize_message(
        to_msg(StepRecord(
            episode=1, step=7, observation=rng.normal(size=25), achieved_goal=rng.normal(size=3),
            desired_goal=rng.normal(size=3), action=rng.uniform(-1, 1, 4), reward=-1.0,
            terminated=False, truncated=False, is_success=False,
        ))
    )  # fmt: skip
    command = serialize_message(to_msg(JointCommand(1, 7, rng.uniform(-1, 1, 4))))
    with tempfile.TemporaryDirectory() as directory:
        core = BagRecorderCore(Path(directory) / "bag")
        costs: dict[str, float] = {}
        t_ns = time.time_ns()
        start = time.perf_counter()
        for topic, cdr in (("/pher/a/step", step), ("/pher/a/joint_command", command)):
            t_ns += 1000
            core.write(topic, STEP_TYPE, cdr, t_ns)  # the first message of a topic registers it (schema, typestore)
        first_ms = (time.perf_counter() - start) * 1e3
        for name, topic, cdr in (("step", "/pher/a/step", step), ("command", "/pher/a/joint_command", command)):
            start = time.perf_counter()
            for _ in range(args.messages):
                t_ns += 1000
                core.write(topic, STEP_TYPE, cdr, t_ns)
            costs[name] = (time.perf_counter() - start) / args.messages * 1e6
        start = time.perf_counter()
        core.close()
        close_ms = (time.perf_counter() - start) * 1e3
    print(
        f"write: step record {costs['step']:.1f} µs, command {costs['command']:.1f} µs per message; "
        f"each topic's first message {first_ms / 2:.1f} ms; close {close_ms:.1f} ms"
    )


if __name__ == "__main__":
    main()
