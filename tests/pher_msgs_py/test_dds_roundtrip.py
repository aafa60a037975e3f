"""One round trip of every record type through real DDS between two processes."""

from __future__ import annotations

import sys

import pytest

from pher_msgs_py import EnvSpec, JointCommand, LearnerStats, PolicyStats, StepRecord, WeightsPayload
from pher_msgs_py.qos_profiles import LATCHED_QOS
from pher_msgs_py.ros_messages import to_msg
from tests.harness.processes import spin_until, wait_for_publishers
from tests.pher_msgs_py.record_samples import samples

DECODERS = {
    "step": StepRecord.from_msg,
    "command": JointCommand.from_msg,
    "spec": EnvSpec.from_msg,
    "weights": WeightsPayload.from_msg,
    "learner_stats": LearnerStats.from_msg,
    "policy_stats": PolicyStats.from_msg,
}


def same(a: object, b: object) -> bool:
    if isinstance(a, JointCommand) and isinstance(b, JointCommand):
        return (a.episode, a.step, a.action.tobytes()) == (b.episode, b.step, b.action.tobytes())
    if isinstance(a, EnvSpec):
        return a == b
    return bool(a.equals(b))  # type: ignore[attr-defined]


@pytest.mark.dds
def test_every_record_survives_real_dds(ros_node, spawn) -> None:  # type: ignore[no-untyped-def]
    publisher = spawn([sys.executable, "-m", "tests.pher_msgs_py.publish_records"], "record_publisher")
    expected = samples()
    topics = [f"/pher_test/{name}" for name in expected]
    wait_for_publishers(ros_node, topics, timeout=20.0, processes=[publisher])
    received: dict[str, object] = {}
    for name, record in expected.items():
        message_type = type(to_msg(record))  # type: ignore[attr-defined]

        def store(message: object, name: str = name) -> None:
            received[name] = DECODERS[name](message)  # type: ignore[operator]

        ros_node.create_subscription(message_type, f"/pher_test/{name}", store, LATCHED_QOS)
    assert spin_until(ros_node, lambda: len(received) == len(expected), timeout=20.0), sorted(received)
    for name, record in expected.items():
        assert same(received[name], record), name
    assert publisher.stop() == 0
