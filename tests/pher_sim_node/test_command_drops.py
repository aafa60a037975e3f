"""The sim node counts every command message it never took (issue 16), on /diagnostics.

A real sim process, a burst of commands far beyond the command QoS depth (keep_last 10): the commands the
sim took (accepted + rejected, its own counters) plus those it reports as never received equal exactly
what was published.
"""

from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Float64MultiArray

from pher_msgs_py import JointCommand, topics
from pher_msgs_py.drops import drops_from_status
from tests.harness.processes import spin_until, wait_for_publishers

pytestmark = pytest.mark.dds


def test_commands_lost_in_a_burst_are_counted_exactly(ros_node: Any, spawn: Any) -> None:
    sim_id = "command_drops"
    process = spawn(
        [sys.executable, "-m", "pher_sim_node", "--ros-args", "-p", "env_id:=FetchReach-v4", "-p", f"sim_id:={sim_id}",
         "-p", "diagnostics_period_s:=0.2", "-p", "step_timeout_s:=0.0"],
        "sim",
    )  # fmt: skip
    counters: dict[str, int] = {}
    drops: dict[str, int] = {}
    received: dict[str, int] = {}
    command_topic = topics.command_topic(sim_id)

    def on_diagnostics(message: DiagnosticArray) -> None:
        for status in message.status:
            if status.hardware_id == sim_id:
                counters.update({v.key: int(v.value) for v in status.values if v.value.lstrip("-").isdigit()})
            parsed = drops_from_status(status)
            if parsed is not None and parsed[0] == f"sim_{sim_id}":
                drops.update(parsed[1])
                received.update({v.key: int(v.value) for v in status.values if v.key == f"{command_topic} (received)"})

    ros_node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS_TOPIC, on_diagnostics, 50)
    publisher = ros_node.create_publisher(Float64MultiArray, command_topic, topics.COMMAND_QOS)
    wait_for_publishers(ros_node, [topics.step_topic(sim_id)], 30.0, [process])
    assert spin_until(ros_node, lambda: publisher.get_subscription_count() > 0 and bool(counters), 20.0)
    time.sleep(0.5)
    stale = JointCommand(999_999, 0, np.zeros(4)).to_msg()  # never applicable: every one taken is rejected
    publisher.publish(stale)
    assert spin_until(ros_node, lambda: counters.get("rejected_total") == 1, 10.0), counters
    published = 1
    for _ in range(3000):
        publisher.publish(stale)
        published += 1
    taken = lambda: counters.get("rejected_total", 0) + counters.get("commands_accepted", 0)  # noqa: E731
    assert spin_until(ros_node, lambda: taken() + drops.get(command_topic, 0) == published, 20.0), (
        published, counters, drops, received
    )  # fmt: skip
    spin_until(ros_node, lambda: False, 1.0)  # nothing more arrives: the sum stays exact
    assert taken() + drops[command_topic] == published and drops[command_topic] > 0, (counters, drops)
    assert received[f"{command_topic} (received)"] == taken()
    assert process.returncode is None
