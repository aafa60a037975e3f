"""A SIGKILLed pher-record loses at most its chunk period; reindex recovers the rest; a respawn counts the gap.

Real processes, real DDS, real files: a publisher at 200 Hz stamps every message with its index and wall
time; the recorder (``--chunk-period 0.5``) is SIGKILLed; ``pher-bag reindex`` recovers the killed split;
every message published more than the chunk period (+ slack) before the kill is in it, bit for bit. A
recorder restarted with ``--append`` counts, as never received, exactly the messages between the last
one in the bag and its first.
"""

from __future__ import annotations

import re
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray

from pher_msgs_py.bag import open_bag_set
from pher_msgs_py.bag.reindex import RecoveryStatus, reindex
from pher_msgs_py.tools.record import NODE_NAME as RECORDER_NODE
from tests.harness.diagnostics import DropReports
from tests.harness.processes import NodeProcess
from tests.harness.waiting import spin_until

pytestmark = pytest.mark.dds
TOPIC = "/pher/steady/step"
RATE_HZ = 200
CHUNK_PERIOD_S = 0.5
SLACK_S = 0.25
"""Timer period of the recorder's chunk check (0.1 s) + DDS delivery + scheduling on a loaded 2-core machine."""


def _indices_and_times(split: Path) -> list[tuple[int, float]]:
    bag_set = open_bag_set(split)
    assert not bag_set.problems, bag_set.problems
    out = []
    for message in bag_set.messages({TOPIC}):
        data = deserialize_message(message.cdr, Float64MultiArray).data
        out.append((int(data[0]), float(data[1])))
    return out


def test_sigkilled_recorder_loses_at_most_its_chunk_period(
    ros_node: Node, spawn: Callable[..., NodeProcess], tmp_path: Path
) -> None:
    bag = tmp_path / "bag"
    reports = DropReports(ros_node)
    publisher = spawn(
        [sys.executable, "-m", "tests.pher_msgs_py.tools.steady_publisher", TOPIC, str(RATE_HZ)], "publisher"
    )
    recorder = spawn(
        [sys.executable, "-m", "pher_msgs_py.tools.record", str(bag), TOPIC, "--chunk-period", str(CHUNK_PERIOD_S),
         "--discovery-period", "0.2"],
        "recorder",
    )  # fmt: skip
    # 3 s of messages through the recorder's callbacks (its /diagnostics count): the bag must hold >= 2 s of them
    spin_until(
        ros_node, lambda: reports.received(RECORDER_NODE, recorder.pid, TOPIC) >= 3 * RATE_HZ, 60.0,
        f"the recorder has received {3 * RATE_HZ} messages", processes=[recorder, publisher],
        describe=lambda: reports.received(RECORDER_NODE, recorder.pid, TOPIC),
    )  # fmt: skip
    recorder.send(signal.SIGKILL)
    killed_at = time.time()
    recorder.wait(10)
    report = reindex(bag)
    (split,) = report.splits
    assert split.status is RecoveryStatus.RECOVERED and split.messages_lost == 0, split.describe()
    recovered = _indices_and_times(bag / "split_0000")
    first, last = recovered[0][0], recovered[-1][0]
    assert [i for i, _ in recovered] == list(range(first, last + 1)), "a gap inside the recovered part"
    window = killed_at - recovered[-1][1]
    print(f"loss window at SIGKILL: {window:.3f} s of messages (chunk period {CHUNK_PERIOD_S} s)")
    assert window <= CHUNK_PERIOD_S + SLACK_S, f"lost {window:.3f} s, the bound is {CHUNK_PERIOD_S} s + slack"
    assert len(recovered) >= 2 * RATE_HZ, len(recovered)

    # a respawned recorder (--append) continues in a new split and counts what it missed meanwhile (the
    # publisher goes on at 200 Hz while the new process starts)
    second = spawn(
        [sys.executable, "-m", "pher_msgs_py.tools.record", str(bag), TOPIC, "--append", "--discovery-period", "0.2"],
        "recorder2",
    )  # fmt: skip
    spin_until(
        ros_node, lambda: reports.dropped(RECORDER_NODE, second.pid, TOPIC) > 0, 60.0,
        "the respawned recorder reports the messages it missed", processes=[second, publisher],
        describe=lambda: reports.latest,
    )  # fmt: skip
    assert second.stop(signal.SIGINT, timeout=30) == 0, second.log()
    publisher.stop()
    resumed = _indices_and_times(bag / "split_0001")
    missed = resumed[0][0] - last - 1
    counted = re.search(r"never received \{'" + re.escape(TOPIC) + r"': (\d+)\}", second.log())
    assert counted is not None, second.log()
    assert int(counted.group(1)) == missed > 0, (counted.group(0), missed)
