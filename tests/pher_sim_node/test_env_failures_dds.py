"""Env failures in real pher_sim_node processes (real DDS, real MuJoCo, a fault injected by faults.py).

A failed ``env.step`` (or a NaN observation) in a batch process kills neither its lockstep thread nor the other
envs' open episodes, and in a single sim it keeps the stream in step with the env: the failed env abandons its
episode and starts the next one, the others go on, and only an env that cannot reset ends its process (exit 1,
one stderr line), for the supervisor to respawn.
"""

from __future__ import annotations

import os
import sys
import time
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from std_msgs.msg import Float64MultiArray

from pher_msgs_py import JointCommand, StepRecord, qos_profiles, topics
from pher_msgs_py.ros_messages import to_msg
from pher_sim_node import envs  # noqa: F401 - registers the gymnasium-robotics envs for the local replay
from pher_sim_node.gym_client import EpisodeAbandonedError, RosGoalEnv
from tests.harness.processes import NodeProcess, spin_until, wait_for_publishers
from tests.pher_sim_node.test_batch_node_dds import SIMS, BatchClient

pytestmark = [pytest.mark.dds, pytest.mark.timeout(120)]
FAULTY = 1
"""The env of the batch whose third step fails."""


def start_faulty(spawn: Any, name: str, fault: str, parameters: dict[str, object]) -> NodeProcess:
    args = [sys.executable, "-m", "tests.pher_sim_node.faults", "--ros-args", "-p", "env_id:=FetchReach-v4"]
    for key, value in parameters.items():
        args += ["-p", f"{key}:={value}"]
    return spawn(args, name, env=dict(os.environ, PHER_TEST_FAULT=fault))  # type: ignore[no-any-return]


def test_a_failed_env_of_a_batch_abandons_its_episode_and_the_others_go_on(spawn: Any, ros_node: Any) -> None:
    process = start_faulty(spawn, "bat_f0", f"{FAULTY}:3:raise_after",
                           {"sim_id": "bat_f0", "batch_sim_ids": f"[{','.join(SIMS)}]", "diagnostics_period_s": 0.2})  # fmt: skip
    wait_for_publishers(ros_node, [topics.step_batch_topic("bat_f0")], 60.0, [process])
    client = BatchClient(ros_node, "bat_f0", SIMS)
    statuses: dict[str, DiagnosticStatus] = {}

    def on_diagnostics(message: DiagnosticArray) -> None:
        statuses.update((status.hardware_id, status) for status in message.status)

    ros_node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS_TOPIC, on_diagnostics, 10)
    client.ready(60.0)
    seen: dict[int, list[tuple[int, int]]] = {j: [] for j in range(len(SIMS))}
    for _round in range(6):
        while True:  # the next batch that moves an env (the matched-subscriber republish of step 0 may come twice)
            records = client.next_batch()
            fresh = [(i, d) for i, d in records if (d.episode, d.step) not in seen[i]]
            if fresh:
                break
        for index, decoded in fresh:
            seen[index].append((decoded.episode, decoded.step))
        if _round < 5:
            client.answer(records, {j: np.zeros(4) for j in range(len(SIMS))})
    steps = [(0, k) for k in range(6)]
    assert seen == {0: steps, FAULTY: [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2)], 2: steps}
    assert process.returncode is None, process.log()

    def values(sim: str) -> dict[str, str]:
        return {kv.key: kv.value for kv in statuses[sim].values} if sim in statuses else {}

    assert spin_until(ros_node, lambda: values(SIMS[FAULTY]).get("env_failures") == "1", 10.0), values(SIMS[FAULTY])
    assert [values(sim)["env_failures"] for sim in SIMS] == ["0", "1", "0"]
    faulty = statuses[SIMS[FAULTY]]
    assert faulty.level == DiagnosticStatus.WARN, faulty.message
    assert "1 env failure, last at (0, 2): InjectedFaultError" in faulty.message
    assert statuses[SIMS[0]].level == DiagnosticStatus.OK
    assert "episode 0 abandoned" in process.log()


def test_a_sim_whose_env_cannot_reset_after_a_failure_exits_1_naming_it(spawn: Any, ros_node: Any) -> None:
    """...and reports the failure first: the dying process's last ``/diagnostics`` report counts the env failure
    that preceded the failed reset (its next periodic report never comes, so run_stack would not see it). The period
    here (30 s) is longer than the test: the report that names the failure can only be the dying process's last."""
    process = start_faulty(spawn, "fail_reset", "0:2:raise_before:resets_fail",
                           {"sim_id": "fail_reset", "diagnostics_period_s": 30.0})  # fmt: skip
    reported: list[dict[str, str]] = []
    ros_node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS_TOPIC, lambda message: reported.extend(
        {kv.key: kv.value for kv in status.values} for status in message.status if status.hardware_id == "fail_reset"
    ), 10)  # fmt: skip
    wait_for_publishers(ros_node, [topics.step_topic("fail_reset"), topics.DIAGNOSTICS_TOPIC], 60.0, [process])
    records: list[StepRecord] = []
    ros_node.create_subscription(Float64MultiArray, topics.step_topic("fail_reset"),
                                 lambda m: records.append(StepRecord.from_msg(m)), qos_profiles.STEP_QOS)  # fmt: skip
    publisher = ros_node.create_publisher(
        Float64MultiArray, topics.command_topic("fail_reset"), qos_profiles.COMMAND_QOS
    )
    answered: set[tuple[int, int]] = set()

    def answer_and_check() -> bool:
        for record in records:
            if (record.episode, record.step) not in answered:
                answered.add((record.episode, record.step))
                publisher.publish(to_msg(JointCommand(record.episode, record.step, np.zeros(4))))
        return process.returncode is not None

    assert spin_until(ros_node, answer_and_check, 30.0), "the sim did not end"
    assert process.returncode == 1
    assert sorted(answered) == [(0, 0), (0, 1)], "step (0, 1)'s command failed; nothing followed"
    log = process.log()
    assert "pher_sim_node: error: a worker thread died: fail_reset: env.reset failed: InjectedFaultError" in log, log
    assert spin_until(ros_node, lambda: bool(reported), 2.0), "no last diagnostics report"
    assert [report["env_failures"] for report in reported] == ["1"], reported


def test_ros_goal_env_raises_episode_abandoned_and_its_reset_returns_the_sims_next_episode(
    spawn: Any, ros_node: Any
) -> None:
    """A gymnasium client of a sim whose env fails on its 3rd step: that ``step`` raises EpisodeAbandonedError at
    once (not after its step timeout: the sim's new step 0 says what happened), and ``reset()`` returns the sim's
    next episode, the local env's next unseeded reset, after which the client steps on."""
    process = start_faulty(spawn, "gym_f", "0:3:raise_after", {"sim_id": "gym_f", "seed": 4})
    wait_for_publishers(ros_node, [topics.step_topic("gym_f")], 60.0, [process])
    env = RosGoalEnv("gym_f", context=ros_node.context, step_timeout_s=30.0)
    local = gym.make("FetchReach-v4")
    try:
        observation, _ = env.reset()
        expected, _ = local.reset(seed=4)
        assert observation["desired_goal"].tobytes() == expected["desired_goal"].tobytes()
        action = np.full(4, 0.1)
        for _ in range(2):
            env.step(action)
            local.step(action)
        started = time.monotonic()
        with pytest.raises(EpisodeAbandonedError, match="abandoned episode 0 at its step 2 and started episode 1"):
            env.step(action)
        assert time.monotonic() - started < 5.0
        with pytest.raises(gym.error.ResetNeeded):
            env.step(action)
        local.step(action)  # the failed step moved the sim's physics too (the fault raises after it)
        observation, _ = env.reset()
        expected, _ = local.reset()
        assert env.last_record is not None and (env.last_record.episode, env.last_record.step) == (1, 0)
        assert observation["observation"].tobytes() == expected["observation"].tobytes()
        assert observation["desired_goal"].tobytes() == expected["desired_goal"].tobytes()
        env.step(action)
        assert env.last_record is not None and (env.last_record.episode, env.last_record.step) == (1, 1)
    finally:
        env.close()
        local.close()
