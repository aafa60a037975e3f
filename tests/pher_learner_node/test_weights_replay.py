"""Replayed weights: a signed payload recorded off /pher/policy/weights and published again never loads again.

The tag binds the run id and the payload's order (the learner's ``incarnation_ns`` and version), and the
policy loads only a payload that orders strictly after the loaded one: so neither an older recorded payload
nor the loaded one itself, published again, changes the policy's weights. Each is counted in ``weights_rejected``; the first
is logged, once.
"""

from __future__ import annotations

import os
import sys
from typing import Any

import pytest
from std_msgs.msg import String, UInt8MultiArray

from pher_learner_node.policy.core import PolicyCore, PolicyMode, RejectReason
from pher_msgs_py import PolicyStats, WeightsPayload
from pher_msgs_py.qos_profiles import LATCHED_QOS, STATS_QOS
from pher_msgs_py.ros_messages import to_msg
from pher_msgs_py.stack_key import KEY_VARIABLE
from pher_msgs_py.topics import POLICY_STATS_TOPIC, POLICY_WEIGHTS_TOPIC, spec_topic
from pher_msgs_py.weights import INCARNATION_KEY
from tests.harness.processes import spin_until, wait_for_publishers
from tests.pher_learner_node.policy.test_core import CONFIG, spec, trained_payload

KEY = "the-learner-and-policy-share-this"
SIM = "eval_0"
INCARNATION = 1_798_000_000_000_000_000
RUN = "t9"


def learner_payload(version: int, seed: int) -> WeightsPayload:
    payload = trained_payload(version, seed=seed)
    return WeightsPayload(version, payload.tensors, {**payload.metadata, INCARNATION_KEY: INCARNATION})


def test_the_core_refuses_the_loaded_payload_and_older_ones_published_again() -> None:
    core = PolicyCore(CONFIG, seed=0, weights_key=KEY.encode())
    core.add_sim(spec(SIM), PolicyMode.EVAL)
    first, second = to_msg(learner_payload(1, 3), KEY.encode()), to_msg(learner_payload(2, 4), KEY.encode())
    assert core.on_weights(first) and core.on_weights(second)
    actor = core.train_actor
    assert not core.on_weights(first) and not core.on_weights(second)
    assert core.train_actor is actor and core.counters.weights_version == 2
    assert core.counters.rejected[RejectReason.STALE_WEIGHTS] == 2 and core.counters.weights_rejected == 2


def test_a_core_of_one_run_refuses_the_weights_of_another_run_signed_with_the_same_key() -> None:
    core = PolicyCore(CONFIG, seed=0, weights_key=KEY.encode(), run_id="run_a")
    core.add_sim(spec(SIM), PolicyMode.EVAL)
    assert not core.on_weights(to_msg(learner_payload(1, 3), KEY.encode(), "run_b"))
    assert core.counters.rejected[RejectReason.MALFORMED_WEIGHTS] == 1 and core.train_actor is None
    assert core.on_weights(to_msg(learner_payload(1, 3), KEY.encode(), "run_a"))


@pytest.mark.dds
@pytest.mark.timeout(120)
def test_a_recorded_payload_published_again_over_dds_is_refused_and_so_is_another_runs(
    ros_node: Any, spawn: Any
) -> None:
    node = ros_node
    node.create_publisher(String, spec_topic(SIM), LATCHED_QOS).publish(to_msg(spec(SIM)))
    learner = node.create_publisher(UInt8MultiArray, POLICY_WEIGHTS_TOPIC, LATCHED_QOS)
    recorded: list[bytes] = []  # what went over the wire, as a recorder on the domain would keep it
    node.create_subscription(UInt8MultiArray, POLICY_WEIGHTS_TOPIC, recorded.append, LATCHED_QOS, raw=True)
    stats: list[PolicyStats] = []
    node.create_subscription(
        type(to_msg(PolicyStats())), POLICY_STATS_TOPIC, lambda m: stats.append(PolicyStats.from_msg(m)), STATS_QOS
    )
    policy = spawn(
        [sys.executable, "-m", "pher_learner_node.policy.node", "--ros-args", "-p", f"eval_sim_ids:=[{SIM}]",
         "-p", "sim_ids:=[unused_train_sim]", "-p", "network.hidden_size:=16", "-p", "network.hidden_layers:=2",
         "-p", "stats_period_s:=0.2", "-p", f"run_id:={RUN}"],
        "policy", env={**os.environ, KEY_VARIABLE: KEY},
    )  # fmt: skip
    wait_for_publishers(node, [POLICY_STATS_TOPIC], timeout=30.0, processes=[policy])

    def latest(predicate: Any, what: str) -> None:
        assert spin_until(node, lambda: bool(stats) and predicate(stats[-1]), 20.0), f"{what}\n{policy.log()}"

    learner.publish(to_msg(learner_payload(1, 3), KEY.encode(), RUN))
    latest(lambda s: s.weights_version == 1, "version 1 loaded")
    assert spin_until(node, lambda: len(recorded) == 1, 10.0)
    learner.publish(to_msg(learner_payload(2, 4), KEY.encode(), RUN))
    latest(lambda s: s.weights_version == 2, "version 2 loaded")
    assert spin_until(node, lambda: len(recorded) == 2, 10.0)
    assert WeightsPayload.from_msg(_decoded(recorded[0]), KEY.encode(), RUN).order == (INCARNATION, 1)  # really signed

    learner.publish(recorded[0])  # the older recorded payload, byte for byte
    latest(lambda s: s.weights_rejected == 1, "the older payload refused")
    learner.publish(recorded[1])  # the loaded one, recorded and published again
    latest(lambda s: s.weights_rejected == 2, "the replayed loaded payload refused")
    assert stats[-1].weights_version == 2 and stats[-1].weights_loaded == 2
    assert policy.log().count("not newer than the loaded version 2") == 1  # logged once, counted twice
    learner.publish(to_msg(learner_payload(3, 5), KEY.encode(), RUN))  # the learner's next one still loads
    latest(lambda s: s.weights_version == 3 and s.weights_loaded == 3, "version 3 loaded")
    learner.publish(to_msg(learner_payload(4, 6), KEY.encode(), "another_run"))  # same key, another run's
    latest(lambda s: s.weights_rejected == 3, "another run's payload refused")
    assert stats[-1].weights_version == 3
    assert policy.stop() == 0


def _decoded(raw: bytes) -> UInt8MultiArray:
    from rclpy.serialization import deserialize_message

    message: UInt8MultiArray = deserialize_message(raw, UInt8MultiArray)
    return message
