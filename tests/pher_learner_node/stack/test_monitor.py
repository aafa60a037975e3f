"""run_stack's monitor: each sim's env failures, read from the sims' real /diagnostics statuses and summed over
respawns (ROS-free but for the sim's status builder, which needs a node to exist; nothing crosses DDS)."""

from __future__ import annotations

import os
import signal
from typing import Any

import numpy as np

from pher_learner_node.stack.monitor import EnvFailureTally, env_failures_from_status, supervisor_client
from pher_msgs_py import JointCommand
from pher_msgs_py.drops import DropCounters
from pher_msgs_py.ros_env import DISCOVERY_VARIABLE, Discovery
from pher_sim_node.config import SimConfig
from pher_sim_node.core import SimCore
from pher_sim_node.env_topics import EnvTopics
from tests.pher_sim_node.faults import Fault, FaultyEnv


def test_the_tally_reports_new_failures_and_sums_them_over_a_sims_processes() -> None:
    tally = EnvFailureTally()
    assert [tally.observe("sim_a", n) for n in (0, 1, 1, 3)] == [0, 1, 0, 2]
    assert tally.observe("sim_b", 0) == 0
    assert tally.totals() == {"sim_a": 3}, "a sim without failures is left out"
    assert [tally.observe("sim_a", n) for n in (0, 2)] == [0, 2], "a respawned sim counts from 0 again"
    assert tally.totals() == {"sim_a": 5}


def test_the_count_is_read_from_a_sim_status_and_nothing_else(ros_node: Any) -> None:
    core = SimCore(SimConfig(env_id="FetchReach-v4", sim_id="mon_sim"))
    core.env = FaultyEnv(core.env, 1, Fault.NAN_OBSERVATION)
    topics = EnvTopics(ros_node, core, 0.0, 10.0, False)
    assert env_failures_from_status(topics.status("pher_sim_node")) == 0
    core.handle_command(JointCommand(0, 0, np.zeros(4)))
    status = topics.status("pher_sim_node")
    assert env_failures_from_status(status) == 1 and status.hardware_id == "mon_sim"
    assert "1 env failure, last at (0, 0): ContractError" in status.message
    assert env_failures_from_status(DropCounters().status("pher_policy_node", "123")) is None


def test_the_supervisor_client_collects_signals_and_restores_the_handlers(monkeypatch: Any) -> None:
    """run_stack's node (the tools' node manager): the discovery range is set before rclpy starts, SIGINT and
    SIGTERM are collected instead of raising, the node serves its parameters, and the handlers come back."""
    monkeypatch.delenv(DISCOVERY_VARIABLE, raising=False)
    before = signal.getsignal(signal.SIGINT)
    with supervisor_client("pher_monitor_test", Discovery.LOCALHOST) as (node, _executor, received):
        assert os.environ[DISCOVERY_VARIABLE] == Discovery.LOCALHOST.value
        os.kill(os.getpid(), signal.SIGINT)
        os.kill(os.getpid(), signal.SIGTERM)
        signal.sigtimedwait([], 0)  # a bytecode boundary: the Python handlers have run
        assert received == [signal.SIGINT, signal.SIGTERM]
        assert any(name.endswith("/get_parameters") for name, _ in node.get_service_names_and_types_by_node(
            node.get_name(), node.get_namespace()))  # fmt: skip
    assert signal.getsignal(signal.SIGINT) is before
