"""The sim node counts every command message it never took, on /diagnostics.

A real sim process, a burst of commands far beyond the command QoS depth (keep_last 10): the commands the
sim took (accepted + rejected, its own counters) plus those it reports as never received equal exactly
what was published.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Float64MultiArray

from pher_msgs_py import JointCommand, qos_profiles, topics
from pher_msgs_py.drops import drops_from_status
from pher_msgs_py.ros_messages import to_msg
from tests.harness.processes import wait_for_publishers
from tests.harness.waiting import spin_until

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
    publisher = ros_node.create_publisher(Float64MultiArray, command_topic, qos_profiles.COMMAND_QOS)
    wait_for_publishers(ros_node, [topics.step_topic(sim_id)], 30.0, [process])
    assert spin_until(ros_node, lambda: publisher.get_subscription_count() > 0 and bool(counters), 20.0)
    stale = to_msg(JointCommand(999_999, 0, np.zeros(4)))  # never applicable: every one taken is rejected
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
    # Nothing more arrives: a last command of another kind (3 actions, not 4) follows the burst on the same
    # reliable stream and is the newest in the writer's history, so it is delivered; once the sim counts it, no
    # burst message can still come, and the sum must be exact.
    publisher.publish(to_msg(JointCommand(999_999, 0, np.zeros(3))))
    published += 1
    spin_until(
        ros_node, lambda: counters.get("rejected_wrong_size") == 1, 20.0, "the sim rejects the last command",
        describe=lambda: counters, processes=[process],
    )  # fmt: skip
    assert taken() + drops[command_topic] == published and drops[command_topic] > 0, (counters, drops)
    assert received[f"{command_topic} (received)"] == taken()
    assert process.returncode is None
