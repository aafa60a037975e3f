"""Topic names and the contract version: the one place they are defined (their QoS profiles:
:mod:`pher_msgs_py.qos_profiles`, the ROS side). Plain Python, so that a core can import it without the ROS wheels.

Each simulator instance is one "robot" with namespace ``/pher/<sim_id>``. See docs/topics.md for the table.
"""

from __future__ import annotations

import re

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
