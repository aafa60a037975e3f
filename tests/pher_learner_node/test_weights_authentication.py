"""Authenticated weights: a policy with the stack key loads only payloads signed with it.

The wheels have no DDS security, so anyone on the domain can publish on /pher/policy/weights. A
rogue publisher with the wrong key (and one with no signature) changes nothing: the payload is
counted as rejected like a malformed one, and the policy keeps acting with the learner's weights.
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest
from std_msgs.msg import Float64MultiArray, String, UInt8MultiArray

from pher_learner_node.policy.core import PolicyCore, PolicyMode, RejectReason
from pher_msgs_py import JointCommand, PolicyStats
from pher_msgs_py.qos_profiles import COMMAND_QOS, LATCHED_QOS, STATS_QOS, STEP_QOS
from pher_msgs_py.ros_messages import to_msg
from pher_msgs_py.stack_key import KEY_VARIABLE
from pher_msgs_py.topics import POLICY_STATS_TOPIC, POLICY_WEIGHTS_TOPIC, command_topic, spec_topic, step_topic
from tests.harness.processes import spin_until, wait_for_publishers
from tests.pher_learner_node.policy.test_core import CONFIG, record, spec, trained_payload

KEY = "the-learner-and-policy-share-this"
ROGUE_KEY = "a-rogue-guessing-the-key-wrongly"
SIM = "eval_0"


def test_the_core_with_a_key_counts_wrong_and_missing_signatures_as_malformed() -> None:
    core = PolicyCore(CONFIG, seed=0, weights_key=KEY.encode())
    core.add_sim(spec(SIM), PolicyMode.EVAL)
    assert core.on_weights(to_msg(trained_payload(1), KEY.encode()))
    assert not core.on_weights(to_msg(trained_payload(2, seed=9), ROGUE_KEY.encode()))
    assert not core.on_weights(to_msg(trained_payload(3, seed=9)))
    assert core.counters.weights_version == 1 and core.counters.weights_loaded == 1
    assert core.counters.weights_rejected == 2
    assert core.counters.rejected[RejectReason.MALFORMED_WEIGHTS] == 2


@pytest.mark.dds
def test_a_rogue_publisher_with_a_wrong_key_changes_nothing(ros_node, spawn, tmp_path) -> None:
    node = ros_node
    # the rogues start with the policy (their start-ups overlap) and publish when the test says
    environment = {**os.environ}
    environment.pop(KEY_VARIABLE, None)
    go_rogue, go_unsigned = tmp_path / "go_rogue", tmp_path / "go_unsigned"
    rogue = spawn([sys.executable, "-m", "tests.pher_learner_node.rogue_weights", "7", "9", ROGUE_KEY, str(go_rogue)],
                  "rogue", env=environment)  # fmt: skip
    unsigned = spawn([sys.executable, "-m", "tests.pher_learner_node.rogue_weights", "8", "11", "", str(go_unsigned)],
                     "unsigned", env=environment)  # fmt: skip
    node.create_publisher(String, spec_topic(SIM), LATCHED_QOS).publish(to_msg(spec(SIM)))
    step_publisher = node.create_publisher(Float64MultiArray, step_topic(SIM), STEP_QOS)
    learner_weights = node.create_publisher(UInt8MultiArray, POLICY_WEIGHTS_TOPIC, LATCHED_QOS)
    commands: list[JointCommand] = []
    stats: list[PolicyStats] = []
    node.create_subscription(
        Float64MultiArray, command_topic(SIM), lambda m: commands.append(JointCommand.from_msg(m, 4)), COMMAND_QOS
    )
    node.create_subscription(
        Float64MultiArray, POLICY_STATS_TOPIC, lambda m: stats.append(PolicyStats.from_msg(m)), STATS_QOS
    )
    policy = spawn(
        [sys.executable, "-m", "pher_learner_node.policy.node", "--ros-args", "-p", f"eval_sim_ids:=[{SIM}]",
         "-p", "sim_ids:=[unused_train_sim]", "-p", "network.hidden_size:=16", "-p", "network.hidden_layers:=2",
         "-p", "stats_period_s:=0.2"],
        "policy", env={**os.environ, KEY_VARIABLE: KEY},
    )  # fmt: skip
    wait_for_publishers(node, [command_topic(SIM)], timeout=30.0, processes=[policy])
    assert spin_until(node, lambda: node.get_subscriptions_info_by_topic(step_topic(SIM)) != [], 10.0)

    def ask(episode: int, step: int) -> JointCommand:
        before = len(commands)
        for _ in range(50):  # republish like a lockstep sim until answered
            step_publisher.publish(to_msg(record(episode, step)))
            if spin_until(node, lambda: len(commands) > before, 0.2):
                break
        assert len(commands) > before, f"no command for ({episode}, {step})\n{policy.log()}"
        return commands[-1]

    learner_weights.publish(to_msg(trained_payload(1, seed=3, eval_round=1, eval_episodes=3), KEY.encode()))
    assert spin_until(node, lambda: bool(stats) and stats[-1].weights_loaded == 1, 15.0), policy.log()
    assert ask(0, 0).step == 0
    before = ask(0, 5).action

    go_rogue.touch()
    assert spin_until(node, lambda: stats[-1].weights_rejected == 1, 30.0), rogue.log() + policy.log()
    rogue.stop()
    go_unsigned.touch()
    assert spin_until(node, lambda: stats[-1].weights_rejected == 2, 30.0), unsigned.log() + policy.log()
    unsigned.stop()
    assert stats[-1].weights_version == 1 and stats[-1].weights_loaded == 1
    assert np.array_equal(before, ask(0, 5).action)  # still the learner's weights, same eval round

    learner_weights.publish(to_msg(trained_payload(3, seed=9, eval_round=2, eval_episodes=3), KEY.encode()))
    assert spin_until(node, lambda: stats[-1].weights_version == 3, 15.0), policy.log()
    assert ask(1, 0).step == 0  # the learner's new round admits a new episode with the new weights
    assert not np.array_equal(before, ask(1, 5).action)  # the real learner still gets through
    assert policy.stop() == 0
