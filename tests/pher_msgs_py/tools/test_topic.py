"""pher-topic against a real publisher process over real DDS (loopback, private domain)."""

from __future__ import annotations

import re
import sys
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import pytest
import yaml
from rclpy.node import Node

from tests.harness.processes import NodeProcess, wait_for_publishers
from tests.pher_msgs_py.tools.cli import topic

pytestmark = pytest.mark.dds

STEP, SPEC, STATES = "/pher/sim_a/step", "/pher/sim_a/spec", "/pher/sim_a/joint_states"
RATE_HZ = 50.0
PATIENT = ("--wait", "15", "--timeout", "15")
"""Discovery and first delivery can take seconds on a loaded 2-core machine; both return as soon as done."""


def test_list_echo_hz_info_against_a_publisher(ros_node: Node, spawn: Callable[..., NodeProcess]) -> None:
    """list, echo, hz and info against a real publisher process.

    ``pher-topic info`` waits, bounded, for the node names when their discovery data lags the endpoints,
    rather than printing ``Node name: _NODE_NAME_UNKNOWN_``."""
    publisher = spawn(
        [sys.executable, "-m", "tests.pher_msgs_py.tools.stack_publisher", "--sims", "sim_a", "--episodes", "1",
         "--steps", "3", "--rate", str(RATE_HZ), "--forever"],
        "stack_publisher",
    )  # fmt: skip
    wait_for_publishers(ros_node, [STEP, SPEC, STATES], timeout=20, processes=[publisher])

    # the read-only commands run at once, each its own process; hz alone after them, so its rate is unloaded
    with ThreadPoolExecutor(max_workers=6) as pool:
        runs = [pool.submit(topic, *args) for args in (
            ("list", "-t", "--wait", "6"),
            ("echo", STEP, "--once", "--decode", *PATIENT),
            ("echo", SPEC, "--once", "--decode", "--field", "env_id", *PATIENT),
            ("echo", STEP, "-n", "2", "--no-arr", *PATIENT),
            ("echo", STATES, "--once", "--csv", "--field", "name", *PATIENT),  # best-effort publisher
            ("info", SPEC, "--wait", "15"),
        )]  # fmt: skip
        listing, step, env, raw, csv, info = (run.result() for run in runs)

    assert listing.returncode == 0, listing.stderr
    assert f"{STEP} [std_msgs/msg/Float64MultiArray]" in listing.stdout.splitlines()
    assert f"{SPEC} [std_msgs/msg/String]" in listing.stdout.splitlines()

    assert step.returncode == 0, step.stderr
    assert step.stdout.endswith("---\n")
    decoded = yaml.safe_load(step.stdout.removesuffix("---\n"))
    assert isinstance(decoded["episode"], int) and isinstance(decoded["step"], int)
    assert len(decoded["observation"]) == 10 and len(decoded["action"]) == 4

    # the spec is latched (transient_local): a late echo still gets it, because echo matches the publisher's QoS
    assert (env.returncode, env.stdout) == (0, "Fake-v0\n---\n"), env.stderr

    assert raw.returncode == 0, raw.stderr
    documents = [d for d in raw.stdout.split("---\n") if d.strip()]
    assert len(documents) == 2
    assert yaml.safe_load(documents[0])["data"] == "<sequence type: double, length: 26>"

    assert (csv.returncode, csv.stdout) == (0, "j1,j2\n"), csv.stderr

    hz = topic("hz", STEP, "--timeout", "3.5", "--wait", "15")
    assert hz.returncode == 0, hz.stderr
    rates = [float(r) for r in re.findall(r"average rate: ([0-9.]+)", hz.stdout)]
    assert len(rates) >= 2, hz.stdout
    assert 0.7 * RATE_HZ < rates[-1] < 1.3 * RATE_HZ, hz.stdout

    assert info.returncode == 0, info.stderr
    assert "Type: std_msgs/msg/String\nPublisher count: 1\n" in info.stdout
    publishers = info.stdout.split("Publishers:")[1].split("Subscriptions:")[0]
    assert "Node name: stack_publisher" in publishers
    assert "Durability: TRANSIENT_LOCAL" in publishers and "Reliability: RELIABLE" in publishers
    assert publisher.returncode is None, publisher.log()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["echo", "/pher/nobody/step", "--wait", "0.5"], "pher-topic: error: topic /pher/nobody/step not found within 0.5 s"),
        (["hz", "/pher/nobody/step", "--wait", "0.5"], "pher-topic: error: topic /pher/nobody/step not found"),
        (["info", "/pher/nobody/step", "--wait", "0.5"], "pher-topic: error: topic /pher/nobody/step not found"),
        (["echo", "/x", "--type", "no_such_msgs/msg/Foo"],
         "pher-topic: error: cannot import message type 'no_such_msgs/msg/Foo' of topic /x: No module named 'no_such_msgs'"),
        (["echo", "/x", "--type", "std_msgs/msg/NoSuchType"], "pher-topic: error: cannot import message type 'std_msgs/msg/NoSuchType'"),
        (["echo", "/x", "--type", "String"], "pher-topic: error: cannot import message type 'String' of topic /x: message type"),
    ],
)  # fmt: skip
def test_clear_one_line_errors(args: list[str], message: str) -> None:
    result = topic(*args)
    assert result.returncode == 1
    assert result.stderr.startswith(message), result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr


def test_timeout_without_a_message_exits_2() -> None:
    result = topic("echo", "/pher/silent/spec", "--type", "std_msgs/msg/String", "--once", "--timeout", "0.5")
    assert result.returncode == 2
    assert result.stderr == "pher-topic: no message on /pher/silent/spec within 0.5 s\n"
