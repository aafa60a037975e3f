"""The robot bridge node over real DDS, with FetchReach's physics as simulated hardware behind it
(examples/simulated_fetch_reach.py, stepped once per 25 Hz tick): the standalone policy node reaches its goals
through it; the e-stop stops every apply until cleared; a stale command is zeroed after the timeout."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from std_msgs.msg import Bool, Float64MultiArray

from pher_learner_node.policy.export import export_checkpoint
from pher_msgs_py import JointCommand, StepRecord, qos_profiles, topics
from pher_msgs_py.ros_messages import to_msg
from tests.harness.processes import NodeProcess, spin_until, wait_for_publishers

HARDWARE = "examples.simulated_fetch_reach:SimulatedFetchReach"


def bridge_args(sim_id: str, *parameters: str) -> list[str]:
    return [sys.executable, "-m", "pher_sim_node.robot_bridge_node", "--ros-args", "-p", f"robot:={HARDWARE}",
            "-p", f"sim_id:={sim_id}", "-p", "rate_hz:=25.0", "-p", "diagnostics_period_s:=0.1",
            *[item for parameter in parameters for item in ("-p", parameter)]]  # fmt: skip


class BridgeWatcher:
    """The test's view of one bridge: its step records and its /diagnostics values."""

    def __init__(self, node: Any, sim_id: str) -> None:
        self.node = node
        self.sim_id = sim_id
        self.records: list[StepRecord] = []
        self.diagnostics: list[dict[str, str]] = []
        self.levels: list[bytes] = []
        self.on_record: Callable[[StepRecord], None] | None = None
        node.create_subscription(Float64MultiArray, topics.step_topic(sim_id), self._on_step, qos_profiles.STEP_QOS)
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS_TOPIC, self._on_diagnostics, 100)

    def _on_step(self, message: Float64MultiArray) -> None:
        record = StepRecord.from_msg(message)
        self.records.append(record)
        if self.on_record is not None:
            self.on_record(record)

    def _on_diagnostics(self, message: DiagnosticArray) -> None:
        for status in message.status:
            if status.hardware_id == self.sim_id and status.name.startswith("pher_robot_bridge"):
                self.diagnostics.append({value.key: value.value for value in status.values})
                self.levels.append(status.level)

    def value(self, key: str) -> float:
        return float(self.diagnostics[-1][key]) if self.diagnostics else float("nan")

    def wait(self, predicate: Callable[[], bool], timeout: float, what: str, *processes: NodeProcess) -> None:
        if not spin_until(self.node, predicate, timeout):
            logs = "\n".join(f"--- {p.name}\n{p.log()[-2000:]}" for p in processes)
            raise AssertionError(f"timed out waiting for {what}\n{logs}")


def driven_early_in_an_episode(watcher: BridgeWatcher, since: int) -> bool:
    """Commands have moved the arm at 3 steps of an episode that started after record ``since`` arrived and still
    has 40 of its 50 steps to go (so what the test does next happens inside one episode)."""
    records = watcher.records[since:]
    starts = [i for i, r in enumerate(records) if r.step == 0]
    if not starts:
        return False
    episode = records[starts[-1] :]
    return sum(r.action.any() for r in episode) >= 3 and episode[-1].step <= 10


class Commander:
    """Answers every new record of the bridge with ``action`` while ``answering`` (the test acting as a policy)."""

    def __init__(self, node: Any, watcher: BridgeWatcher, action: list[float]) -> None:
        self.publisher = node.create_publisher(Float64MultiArray, topics.command_topic(watcher.sim_id),
                                               qos_profiles.COMMAND_QOS)  # fmt: skip
        self.action = np.array(action)
        self.answering = True
        self.sent = 0
        watcher.on_record = self._answer

    def _answer(self, record: StepRecord) -> None:
        if self.answering and not record.done:
            self.publisher.publish(to_msg(JointCommand(record.episode, record.step, self.action)))
            self.sent += 1


@pytest.mark.dds
@pytest.mark.slow
@pytest.mark.timeout(240)
def test_the_standalone_policy_reaches_its_goals_through_the_bridge(
    reach_checkpoint: Path,
    spawn: Callable[..., NodeProcess],
    ros_node: Any,
    tmp_path: Path,
) -> None:
    """An exported FetchReach policy (test success >= 0.9 in process) served by pher-policy-node drives the
    simulated arm in real time through the bridge: most of its full episodes end at the goal."""
    onnx = tmp_path / "policy.onnx"
    export_checkpoint(reach_checkpoint, onnx)
    watcher = BridgeWatcher(ros_node, "reach_robot")
    bridge = spawn(bridge_args("reach_robot", "command_timeout_s:=0.5", "seed:=5"), "bridge")
    wait_for_publishers(ros_node, [topics.spec_topic("reach_robot")], 30.0, [bridge])
    policy = spawn([sys.executable, "-m", "pher_learner_node.policy.node", "--ros-args",
                    "-p", f"policy_file:={onnx}", "-p", "sim_ids:=[reach_robot]"], "policy")  # fmt: skip

    def full_episodes() -> list[StepRecord]:
        """Closing records of the episodes that started after the policy's first command was applied."""
        driven = {r.episode for r in watcher.records if r.step == 1 and r.action.any()}
        return [r for r in watcher.records if r.truncated and r.episode in driven]

    watcher.wait(lambda: len(full_episodes()) >= 5, 150.0, "5 episodes driven by the policy", bridge, policy)
    closing = full_episodes()[:5]
    assert sum(r.is_success for r in closing) >= 4, [(r.episode, r.is_success) for r in closing]
    assert watcher.value("commands_held") > 0 and watcher.value("estop") == 0.0
    assert "standalone: onnx policy" in policy.log()
    assert policy.stop() == 0 and bridge.stop() == 0


@pytest.mark.dds
@pytest.mark.timeout(120)
def test_while_the_estop_is_engaged_no_command_reaches_the_hardware(
    spawn: Callable[..., NodeProcess], ros_node: Any
) -> None:
    """Engaged: the commands keep coming and are dropped, apply is never called (the simulated arm is frozen, every
    record's action is zero). Cleared: the next commands move the arm again."""
    watcher = BridgeWatcher(ros_node, "estop_robot")
    bridge = spawn(bridge_args("estop_robot", "command_timeout_s:=0.0"), "bridge")
    wait_for_publishers(ros_node, [topics.spec_topic("estop_robot")], 30.0, [bridge])
    commander = Commander(ros_node, watcher, [0.2, 0.0, 0.0, 0.0])
    estop = ros_node.create_publisher(Bool, "/pher/estop_robot/estop", 10)
    since = len(watcher.records)
    watcher.wait(lambda: driven_early_in_an_episode(watcher, since), 30.0, "commands applied", bridge)

    estop.publish(Bool(data=True))
    watcher.wait(lambda: watcher.value("estop") == 1.0, 10.0, "the e-stop engaged", bridge)
    engaged_at = len(watcher.records)
    applied = watcher.value("actions_applied")
    estopped = watcher.value("commands_estopped")
    watcher.wait(lambda: watcher.value("estopped_ticks") >= 10, 10.0, "10 ticks under the e-stop", bridge)
    assert watcher.value("actions_applied") == applied  # the hardware received nothing
    assert watcher.value("commands_estopped") > estopped  # while commands were still being sent
    during = [r for r in watcher.records[engaged_at:] if r.step > 0]
    if during and during[0].action.any():
        during = during[1:]  # a record already in flight when the e-stop engaged may arrive after its status
    assert len(during) >= 5 and not any(r.action.any() for r in during)
    same_episode = [r for r in during if r.episode == during[0].episode]
    for record in same_episode[1:]:  # the simulated arm did not move
        np.testing.assert_array_equal(record.observation, same_episode[0].observation)

    estop.publish(Bool(data=False))
    watcher.wait(lambda: watcher.value("estop") == 0.0, 10.0, "the e-stop cleared", bridge)
    cleared_at = len(watcher.records)
    watcher.wait(lambda: any(r.action.any() for r in watcher.records[cleared_at:]), 10.0, "commands again", bridge)
    watcher.wait(lambda: watcher.value("actions_applied") > applied, 10.0, "applies again", bridge)
    assert commander.sent > 0 and bridge.stop() == 0


@pytest.mark.dds
@pytest.mark.timeout(120)
def test_a_command_older_than_the_timeout_is_replaced_by_zeros(
    spawn: Callable[..., NodeProcess], ros_node: Any
) -> None:
    """With ``timeout_action:=zero``: once the commands stop, the held one is applied until it is older than
    ``command_timeout_s``, then zeros are; the status turns WARN; a new command ends it."""
    watcher = BridgeWatcher(ros_node, "timeout_robot")
    bridge = spawn(bridge_args("timeout_robot", "command_timeout_s:=0.3", "timeout_action:=zero"), "bridge")
    wait_for_publishers(ros_node, [topics.spec_topic("timeout_robot")], 30.0, [bridge])
    commander = Commander(ros_node, watcher, [0.0, 0.3, 0.0, 0.0])
    since = len(watcher.records)
    watcher.wait(lambda: driven_early_in_an_episode(watcher, since), 30.0, "commands applied", bridge)
    commander.answering = False
    stopped_at, stopped_diagnostics = len(watcher.records), len(watcher.levels)
    watcher.wait(lambda: watcher.value("timeouts") >= 1, 10.0, "a timeout", bridge)
    watcher.wait(lambda: any(r.step > 0 and not r.action.any() for r in watcher.records[stopped_at:]), 10.0,
                 "a zeroed record", bridge)  # fmt: skip
    after = [r for r in watcher.records[stopped_at:] if r.step > 0]
    first_zero = next(i for i, r in enumerate(after) if not r.action.any())
    assert all(not r.action.any() for r in after[first_zero:])  # zeros from then on, not the held command
    np.testing.assert_array_equal(after[0].action, [0.0, 0.3, 0.0, 0.0])  # held until the timeout
    assert DiagnosticStatus.WARN in watcher.levels[stopped_diagnostics:]
    commander.answering = True
    resumed_at = len(watcher.records)
    watcher.wait(lambda: any(r.action.any() for r in watcher.records[resumed_at:]), 10.0, "commands again", bridge)
    assert bridge.stop() == 0


@pytest.mark.dds
@pytest.mark.timeout(60)
@pytest.mark.parametrize(
    ("robot", "message"),
    [("no_such_module:Robot", "cannot import no_such_module"), ("examples.planar_reach:PlanarReachEnv",
     "is not a subclass of pher_sim_node.robot.Robot"), ("examples.simulated_fetch_reach", "MODULE:CLASS")],
)  # fmt: skip
def test_a_bad_robot_parameter_ends_the_bridge_with_exit_2_and_one_line(
    robot: str, message: str, spawn: Callable[..., NodeProcess]
) -> None:
    bridge = spawn([sys.executable, "-m", "pher_sim_node.robot_bridge_node", "--ros-args", "-p", f"robot:={robot}"],
                   "bridge")  # fmt: skip
    assert bridge.wait(30.0) == 2
    lines = [line for line in bridge.log().splitlines() if "error" in line]
    assert len(lines) == 1 and message in lines[0], bridge.log()
