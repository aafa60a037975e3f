"""The QoS profile of every topic of :mod:`pher_msgs_py.topics`: the ROS side of the contract (rclpy objects), kept
apart from the names so that the cores import the names without rclpy. See docs/topics.md for the table.
"""

from __future__ import annotations

from rclpy.duration import Duration
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
"""Spec, goal and weights: late joiners get the last message."""

STEP_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""Step records: reliable so that no transition of an episode is lost; deep so that a busy learner keeps up."""

COMMAND_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

STATS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

LEARNER_LIVELINESS_S = 2.0
"""The lease of the learner's stats publisher: its DDS participant asserts it (threads of its own, not Python's),
so a subscriber asking for the same lease learns within it that a killed learner is gone, where the ROS graph
keeps a SIGKILLed node's endpoints until the participant's discovery lease (20 s) ends."""

LEARNER_STATS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
    liveliness=LivelinessPolicy.AUTOMATIC,
    liveliness_lease_duration=Duration(seconds=LEARNER_LIVELINESS_S),
)
"""The learner's ``/pher/learner/stats``: STATS_QOS with a liveliness lease (compatible with STATS_QOS readers,
whose lease is infinite; a reader with this profile hears only writers that offer the lease)."""

SENSOR_QOS = qos_profile_sensor_data
"""joint_states, camera images: best effort, keep last 5."""

CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
