"""Every dropped message is counted: publication sequence gaps (exact) and the rmw's message_lost event.

The DDS test is a real publisher process bursting faster than a deliberately slow reader (2 ms per message)
can take; the reader's count must equal exactly what the publisher sent and the reader never got.
"""

from __future__ import annotations

import sys
import time
from typing import Any

import pytest
from rclpy.event_handler import SubscriptionEventCallbacks
from std_msgs.msg import Empty, Float64MultiArray

from pher_msgs_py.drops import DropCounters, SequenceGaps, StepIdGaps, drops_from_status
from pher_msgs_py.qos_profiles import COMMAND_QOS, LATCHED_QOS
from tests.harness.processes import spin_until


def test_sequence_gaps_count_exactly_and_restart_on_a_new_publisher() -> None:
    gaps = SequenceGaps()
    assert [gaps.observe(n) for n in (1, 2, 5, 6, 10)] == [0, 0, 2, 0, 3]
    assert (gaps.received, gaps.lost, gaps.publisher_runs) == (5, 5, 1)
    assert gaps.observe(1) == 0 and gaps.observe(4) == 2  # a respawned publisher numbers from 1 again
    assert (gaps.lost, gaps.publisher_runs) == (7, 2)
    assert gaps.observe(None) == 0 and gaps.without_sequence == 1


def test_a_respawned_reader_counts_from_the_last_number_it_knew() -> None:
    """The recorder's case: its predecessor's last recorded number seeds the count (missed while it was down)."""
    gaps = SequenceGaps(last=100)
    assert gaps.observe(151) == 50 and gaps.lost == 50


def test_counters_round_trip_through_a_diagnostic_status() -> None:
    counters = DropCounters()
    for n in (1, 2, 9):
        counters.observe("/a", {"publication_sequence_number": n})
    counters.on_message_lost("/b", 3)
    status = counters.status("pher_learner", "1234")
    assert drops_from_status(status) == ("pher_learner", {"/a": 6, "/b": 3})
    assert status.hardware_id == "1234" and status.message == "9 messages never received"


@pytest.mark.dds
def test_a_slow_reader_loses_messages_and_the_count_is_exact(ros_node: Any, spawn: Any) -> None:
    topic, published = "/pher_test/burst", 3000
    counters = DropCounters()
    received: list[int] = []

    acknowledge = ros_node.create_publisher(Empty, topic + "_ack", LATCHED_QOS)

    def on_message(message: Float64MultiArray, info: Any) -> None:
        counters.observe(topic, info)
        received.append(int(message.data[0]))
        if received == [0]:
            acknowledge.publish(Empty())  # message 0 taken: the publisher's burst may start
        time.sleep(0.002)  # deliberately slow: the burst overruns the keep_last 10 history

    ros_node.create_subscription(
        Float64MultiArray, topic, on_message, COMMAND_QOS,
        event_callbacks=SubscriptionEventCallbacks(message_lost=lambda e: counters.on_message_lost(topic, e.total_count_change)),
    )  # fmt: skip
    publisher = spawn([sys.executable, "-m", "tests.pher_msgs_py.burst_publisher", topic, str(published)], "burst")
    assert spin_until(ros_node, lambda: f"published {published}" in publisher.log(), 60.0), publisher.log()
    assert spin_until(ros_node, lambda: bool(received) and received[-1] == published - 1, 10.0), received[-5:]
    missing = set(range(published)) - set(received)
    assert received[0] == 0 and len(missing) > 0, "the reader was not slow enough to lose anything"
    assert counters.gaps[topic].lost == len(missing) == published - len(received)
    assert counters.dropped() == {topic: len(missing)}
    # what rmw_fastrtps reports through the QoS event (0 here: keep_last overwrites are not "lost" for it)
    assert counters.lost_events.get(topic, 0) <= len(missing)


def test_step_id_gaps_count_the_missing_records_of_a_sim() -> None:
    """The learner's count (its EventsExecutor gives no sequence numbers): records 0..T per episode, T = 5."""
    gaps = StepIdGaps(episode_steps=5)
    stream = [(0, 0, False), (0, 1, False), (0, 4, False), (0, 4, False), (1, 2, False), (3, 0, False), (3, 5, True)]
    assert [gaps.observe(*record) for record in stream] == [0, 0, 2, 0, 1 + 2, 3 + 6 + 0, 4]
    assert gaps.observe(4, 1, False) == 1  # after a closing record only the new episode's start is missing
    assert gaps.observe(0, 0, False) == 0 and gaps.runs == 2  # a respawned sim starts again
    assert gaps.observe(2_000_000, 0, False) == 0 and gaps.runs == 3  # run_stack's respawn stride: a new run
    assert gaps.lost == 2 + 3 + 9 + 4 + 1
