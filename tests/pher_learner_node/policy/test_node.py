"""The policy node as a real process over DDS; the test plays the sim and the learner.

A malformed weights payload is rejected (counted on /pher/policy/stats) and the node keeps acting
with its previous weights: its deterministic eval-mode actions are unchanged. Training episodes wait for a
learner subscribed to the sim's steps (``wait_for_learner``).
"""

from __future__ import annotations

import array
import itertools
import signal
import sys
from pathlib import Path

import numpy as np
import pytest
import rclpy
from std_msgs.msg import Float64MultiArray, String, UInt8MultiArray

from pher_msgs_py import JointCommand, PolicyStats
from pher_msgs_py.qos_profiles import COMMAND_QOS, LATCHED_QOS, LEARNER_STATS_QOS, STATS_QOS, STEP_QOS
from pher_msgs_py.ros_messages import to_msg
from pher_msgs_py.topics import (
    LEARNER_NODE_NAME,
    LEARNER_STATS_TOPIC,
    POLICY_STATS_TOPIC,
    POLICY_WEIGHTS_TOPIC,
    command_topic,
    spec_topic,
    step_topic,
)
from tests.harness.processes import spin_until, wait_for_publishers
from tests.pher_learner_node.policy.test_core import record, spec, trained_payload

pytestmark = pytest.mark.dds
SIM = "eval_0"


def test_malformed_weights_are_rejected_and_the_previous_weights_keep_acting(ros_node, spawn) -> None:
    """Also: the policy node never loads torch (it acts, validates and loads weights with numpy)."""
    node = ros_node
    spec_publisher = node.create_publisher(String, spec_topic(SIM), LATCHED_QOS)
    spec_publisher.publish(to_msg(spec(SIM)))
    step_publisher = node.create_publisher(Float64MultiArray, step_topic(SIM), STEP_QOS)
    weights_publisher = node.create_publisher(UInt8MultiArray, POLICY_WEIGHTS_TOPIC, LATCHED_QOS)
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
        "policy",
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

    weights_publisher.publish(to_msg(trained_payload(1, seed=3, eval_round=1, eval_episodes=3)))
    assert spin_until(node, lambda: bool(stats) and stats[-1].weights_loaded == 1, 15.0), policy.log()
    assert (ask(0, 0).episode, commands[-1].step) == (0, 0)
    before = ask(0, 5).action
    assert np.array_equal(before, ask(0, 5).action)  # eval mode is deterministic

    bad = to_msg(trained_payload(2, seed=9, eval_round=2, eval_episodes=3))
    raw = bytearray(bytes(bad.data))
    raw[-5] ^= 0x55  # payload corrupted in transit: the CRC no longer matches
    bad.data = array.array("B", bytes(raw))
    weights_publisher.publish(bad)
    assert spin_until(node, lambda: stats[-1].weights_rejected == 1, 15.0), policy.log()
    assert stats[-1].weights_version == 1 and stats[-1].weights_loaded == 1
    after = ask(0, 5).action
    assert np.array_equal(before, after)

    weights_publisher.publish(to_msg(trained_payload(3, seed=9, eval_round=2, eval_episodes=3)))
    assert spin_until(node, lambda: stats[-1].weights_version == 3, 15.0), policy.log()
    assert ask(1, 0).step == 0  # the new round admits a new episode with the new weights
    assert not np.array_equal(before, ask(1, 5).action)
    assert stats[-1].latency_mean_ms > 0 and stats[-1].commands_sent >= 4
    # it loaded three payloads and acted with numpy alone: no torch library is mapped into the process
    maps = Path(f"/proc/{policy.pid}/maps").read_text()
    assert "libtorch" not in maps and "libc10" not in maps
    assert policy.stop() == 0


FAKE_LEARNER = """
import sys, time, rclpy
from std_msgs.msg import Float64MultiArray
from pher_msgs_py.qos_profiles import LEARNER_STATS_QOS, STEP_QOS
from pher_msgs_py.topics import LEARNER_NODE_NAME, LEARNER_STATS_TOPIC, step_topic
rclpy.init()
node = rclpy.create_node(LEARNER_NODE_NAME)
node.create_subscription(Float64MultiArray, step_topic(sys.argv[1]), lambda m: None, STEP_QOS)
node.create_publisher(Float64MultiArray, LEARNER_STATS_TOPIC, LEARNER_STATS_QOS)
time.sleep(3600)
"""
"""A learner as the policy sees one: a node named pher_learner, subscribed to a sim's steps, with a live stats
writer (the real learner needs torch and a run folder; only these two endpoints matter here)."""


def test_training_episodes_wait_for_a_live_learner_subscribed_to_the_sims_steps(ros_node, spawn) -> None:
    """wait_for_learner (the default): a training sim's step 0 is answered only while a node that writes the
    learner stats topic subscribes to its step topic and that writer is alive; when it leaves, an episode under
    way goes on but a new one waits. A hung (SIGSTOPped) or SIGKILLed learner is known gone within its liveliness
    lease (2 s), not the 20 s its endpoints stay in the ROS graph. Acting without a learner subscribed (at the
    start, or while it is respawned) would lose every such episode uncounted (more than ten per env at the
    start of a FetchReach stack run)."""
    sim = "train_w"
    node = ros_node
    node.create_publisher(String, spec_topic(sim), LATCHED_QOS).publish(to_msg(spec(sim)))
    step_publisher = node.create_publisher(Float64MultiArray, step_topic(sim), STEP_QOS)
    commands: list[JointCommand] = []
    node.create_subscription(
        Float64MultiArray, command_topic(sim), lambda m: commands.append(JointCommand.from_msg(m, 4)), COMMAND_QOS
    )
    policy = spawn(
        [sys.executable, "-m", "pher_learner_node.policy.node", "--ros-args", "-p", f"sim_ids:=[{sim}]",
         "-p", "network.hidden_size:=16", "-p", "network.hidden_layers:=2"], "policy",
    )  # fmt: skip
    wait_for_publishers(node, [command_topic(sim)], timeout=30.0, processes=[policy])

    def answered(episode: int, step: int, seconds: float) -> bool:
        """Publish (episode, step) like a lockstep sim republishing it, until a command answers it."""
        for _ in range(int(seconds / 0.2)):
            step_publisher.publish(to_msg(record(episode, step)))
            if spin_until(node, lambda: any((c.episode, c.step) == (episode, step) for c in commands), 0.2):
                return True
        return False

    probes = itertools.count(1000)

    def assert_held(episode: int, step: int, why: str) -> None:
        """(episode, step) is taken and not answered. A mid-episode step (always answered) is answered first,
        so both streams are matched; then the record goes out once, then another mid-episode step. The policy
        answers each step callback before it takes the next (PolicyNode.spin), on one reliable, ordered command
        stream: once the second probe's answer is here, an answer to the record would have come before it."""
        assert answered(next(probes), 1, 20.0), f"no probe answered before ({episode}, {step})\n{policy.log()}"
        step_publisher.publish(to_msg(record(episode, step)))
        assert answered(next(probes), 1, 20.0), f"no probe answered after ({episode}, {step})\n{policy.log()}"
        assert not any((c.episode, c.step) == (episode, step) for c in commands), why

    assert_held(0, 0, "a training episode started with no learner listening")
    spin_until(
        node, lambda: "no learner listens to /pher/train_w/step" in policy.log(), 10.0,
        "the policy logs that no learner listens", processes=[policy],
    )  # fmt: skip
    # a subscriber without a stats writer (a recorder, say) is not a learner, even one named pher_learner
    recorder = rclpy.create_node(LEARNER_NODE_NAME, context=node.context)
    recorder.create_subscription(Float64MultiArray, step_topic(sim), lambda _m: None, STEP_QOS)
    assert_held(0, 0, "a subscriber without a stats writer opened the gate")
    # nor is a stats writer that does not subscribe to this sim's steps (a live stats writer anywhere and a
    # subscriber named pher_learner do not make a learner); a learner is known by its stats writer, not its name,
    # so a remapped one counts (one started with -r __node:=my_learner opens the gate)
    learner = rclpy.create_node("my_learner", context=node.context)
    learner.create_publisher(Float64MultiArray, LEARNER_STATS_TOPIC, LEARNER_STATS_QOS)
    assert_held(0, 0, "a stats writer not subscribed to this sim's steps opened the gate")
    recorder.destroy_node()
    learner.create_subscription(Float64MultiArray, step_topic(sim), lambda _m: None, STEP_QOS)
    assert answered(0, 0, 10.0), policy.log()
    assert answered(0, 1, 5.0)
    learner.destroy_node()
    assert spin_until(node, lambda: "no learner listens to its steps any more" in policy.log(), 10.0), policy.log()
    assert answered(0, 2, 5.0), "an episode under way goes on"
    assert_held(1, 0, "a new training episode started after the learner left")
    # A learner process that hangs (SIGSTOP): its endpoints stay in the graph, its liveliness ends in 2 s, and
    # the gate closes on that alone; it opens again when the learner goes on (SIGCONT).
    fake = spawn([sys.executable, "-c", FAKE_LEARNER, sim], "fake_learner")
    assert answered(1, 0, 20.0), policy.log() + fake.log()

    def fake_in_graph() -> bool:
        readers = node.get_subscriptions_info_by_topic(step_topic(sim))
        return any(reader.node_name == LEARNER_NODE_NAME for reader in readers)

    # this process discovers the fake on its own schedule, which may be later than the policy's: without this
    # wait, the check below could take endpoints not yet discovered for endpoints gone early
    assert spin_until(node, fake_in_graph, 20.0), "this test's node never saw the fake learner's subscription"

    def gate_closes() -> None:
        """The policy logs the learner gone (within the liveliness lease; the endpoints stay 20 s in the graph,
        which the caller checks right after: so the gate closed on liveliness alone)."""
        warned = policy.log().count("no learner listens to its steps any more")
        spin_until(
            node, lambda: policy.log().count("no learner listens to its steps any more") > warned, 10.0,
            "the policy sees the learner gone", processes=[policy],
        )  # fmt: skip

    fake.send(signal.SIGSTOP)
    gate_closes()
    assert fake_in_graph(), "the stopped learner left the graph: the gate did not close on liveliness alone"
    assert_held(2, 0, "a new training episode started while the learner hung")
    fake.send(signal.SIGCONT)
    assert answered(2, 0, 10.0), "the learner went on, and the gate did not open again"
    # a learner killed with SIGKILL: the gate closes within the lease too, while its endpoints stay in the graph
    fake.send(signal.SIGKILL)
    gate_closes()
    assert fake_in_graph()
    assert_held(3, 0, "a new training episode started after the learner was killed")
    policy.stop()
