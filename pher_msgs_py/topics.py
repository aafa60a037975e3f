"""Topic names, QoS profiles and the contract version: the one place they are defined.

Each simulator instance is one "robot" with namespace ``/pher/<sim_id>``. See docs/topics.md for the table.
"""

from __future__ import annotations

import re

from rclpy.duration import Duration
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

CONTRACT_VERSION = 1
"""Bumped on any incompatible change of a record's layout or meaning."""

NAMESPACE = "/pher"
SIM_ID_PATTERN = re.compile(r"^[a-z][a-z0-9_]{0,62}$")

POLICY_WEIGHTS_TOPIC = f"{NAMESPACE}/policy/weights"
LEARNER_STATS_TOPIC = f"{NAMESPACE}/learner/stats"
LEARNER_HOSTS_TOPIC = f"{NAMESPACE}/learner/hosts"
"""Training episodes the learner assembled per sim host: labelled Float64MultiArray, one label per host."""
POLICY_STATS_TOPIC = f"{NAMESPACE}/policy/stats"
DIAGNOSTICS_TOPIC = "/diagnostics"
LEARNER_NODE_NAME = "pher_learner"
"""The learner node's name (a user may remap it: the policy's ``wait_for_learner`` knows a learner by its stats
writer on ``LEARNER_STATS_TOPIC``, not by this name)."""


def check_sim_id(sim_id: str) -> str:
    """Return ``sim_id`` if it is a valid ROS name token (lowercase, digits, underscores), else raise."""
    if not SIM_ID_PATTERN.match(sim_id):
        raise ValueError(
            f"sim_id {sim_id!r} must match {SIM_ID_PATTERN.pattern} (a ROS name token, e.g. 'fetch_push_0')"
        )
    return sim_id


def sim_namespace(sim_id: str) -> str:
    return f"{NAMESPACE}/{check_sim_id(sim_id)}"


def spec_topic(sim_id: str) -> str:
    return f"{sim_namespace(sim_id)}/spec"


def step_topic(sim_id: str) -> str:
    return f"{sim_namespace(sim_id)}/step"


def command_topic(sim_id: str) -> str:
    return f"{sim_namespace(sim_id)}/joint_command"


def step_batch_topic(batch_id: str) -> str:
    """The step records of every sim a batch process serves (:mod:`pher_msgs_py.batch`)."""
    return f"{sim_namespace(batch_id)}/step_batch"


def command_batch_topic(batch_id: str) -> str:
    """The joint commands for every sim of a batch process, one message per round."""
    return f"{sim_namespace(batch_id)}/command_batch"


def joint_states_topic(sim_id: str) -> str:
    return f"{sim_namespace(sim_id)}/joint_states"


def goal_topic(sim_id: str) -> str:
    return f"{sim_namespace(sim_id)}/goal"


def clock_topic(sim_id: str) -> str:
    return f"{sim_namespace(sim_id)}/clock"


def image_topic(sim_id: str) -> str:
    return f"{sim_namespace(sim_id)}/camera/image_raw"


def reset_service(sim_id: str) -> str:
    return f"{sim_namespace(sim_id)}/reset"


def sim_id_from_topic(topic: str) -> str | None:
    """``/pher/<sim_id>/step`` → ``sim_id``; None for any other topic."""
    match = re.match(rf"^{NAMESPACE}/([a-z][a-z0-9_]*)/[a-z_/]+$", topic)
    if match is None or match.group(1) in ("policy", "learner"):
        return None
    return match.group(1)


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
