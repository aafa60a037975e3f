"""pher-record as a real process against a real publisher: counts, splits, SIGTERM closes, SIGKILL loses only the open split."""

from __future__ import annotations

import json
import signal
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
import yaml
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import Reader

from pher_msgs_py.bag.cdr import import_message_class, typestore
from pher_msgs_py.tools.record import NODE_NAME as RECORDER_NODE
from tests.harness.diagnostics import DropReports
from tests.harness.processes import NodeProcess
from tests.harness.waiting import spin_until
from tests.pher_msgs_py.tools.cli import bag

pytestmark = pytest.mark.dds

RELIABLE_TOPICS = (
    "/pher/sim_a/spec",
    "/pher/sim_a/goal",
    "/pher/sim_a/step",
    "/pher/sim_a/joint_command",
    "/pher/learner/stats",
)


def sent_counts(publisher: NodeProcess, timeout: float = 60.0) -> dict[str, int]:
    publisher.wait(timeout)
    lines = [line for line in publisher.log().splitlines() if line.startswith("SENT ")]
    assert publisher.returncode == 0 and lines, publisher.log()
    counts: dict[str, int] = json.loads(lines[0].removeprefix("SENT "))
    return counts


def recorder(spawn: Callable[..., NodeProcess], directory: Path, name: str, *options: str) -> NodeProcess:
    return spawn([sys.executable, "-m", "pher_msgs_py.tools.record", str(directory), *options], name)


def wait_for_every_message(reports: DropReports, process: NodeProcess, sent: dict[str, int]) -> None:
    """Spin until ``process``'s drop report counts every reliable message of ``sent`` as received."""

    def short() -> dict[str, tuple[int, int]]:
        counts = {t: (reports.received(RECORDER_NODE, process.pid, t), sent[t]) for t in RELIABLE_TOPICS}
        return {t: c for t, c in counts.items() if c[0] < c[1]}

    spin_until(
        reports.node, lambda: not short(), 30.0, f"{process.name} has received every reliable message sent",
        describe=lambda: f"(received, sent) short: {short()}", processes=[process],
    )  # fmt: skip


def metadata_counts(split: Path) -> dict[str, int]:
    info = yaml.safe_load((split / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}


def test_sigterm_closes_every_split_and_sigkill_loses_only_the_open_one(
    ros_node: Node, spawn: Callable[..., NodeProcess], tmp_path: Path
) -> None:
    closed_dir, killed_dir = tmp_path / "terminated", tmp_path / "killed"
    terminated = recorder(spawn, closed_dir, "recorder_term", "--split-episodes", "2", "--discovery-period", "0.2")
    killed = recorder(spawn, killed_dir, "recorder_kill", "--split-episodes", "2", "--discovery-period", "0.2")
    reports = DropReports(ros_node)
    publisher = spawn(
        [sys.executable, "-m", "tests.pher_msgs_py.tools.stack_publisher", "--sims", "sim_a", "--episodes", "3",
         "--steps", "4", "--rate", "200", "--wait-subscribers", "2"],
        "stack_publisher",
    )  # fmt: skip
    sent = sent_counts(publisher)
    # Acknowledged means in the reader's history, not yet through the callbacks that write the bag: wait until
    # each recorder reports (on /diagnostics) that its callbacks took every reliable message that was sent.
    for process in (terminated, killed):
        wait_for_every_message(reports, process, sent)
    terminated.send(signal.SIGTERM)
    killed.send(signal.SIGKILL)
    assert terminated.wait(20) == 0, terminated.log()
    killed.wait(20)

    # SIGTERM: every split closed, per-topic counts in the metadata add up to what was sent
    splits = sorted(closed_dir.iterdir())
    assert [s.name for s in splits] == ["split_0000", "split_0001"]  # 2 episodes, then 1
    recorded: dict[str, int] = {}
    for split in splits:
        for name, count in metadata_counts(split).items():
            recorded[name] = recorded.get(name, 0) + count
    for name in RELIABLE_TOPICS:
        assert recorded[name] == sent[name], (name, recorded, sent)
    best_effort = "/pher/sim_a/joint_states"
    assert 0.9 * sent[best_effort] <= recorded[best_effort] <= sent[best_effort]
    # every stored message (real wire bytes) is read by rosbags' Reader and decoded by both deserializers
    for split in splits:
        with Reader(split) as reader:
            for connection, _t, raw in reader.messages():
                typestore().deserialize_cdr(raw, connection.msgtype)
                deserialize_message(raw, import_message_class(connection.msgtype))

    # SIGKILL: split_0000 is complete, split_0001 never got its metadata; the tools say so and load the rest
    info = bag("info", str(killed_dir))
    assert info.returncode == 1, info.stdout + info.stderr
    assert "split_0000: closed" in info.stdout
    assert "split_0001: not closed (recorder killed?)" in info.stdout
    assert "  sim_a: 2\n" in info.stdout
    assert "pher-bag: warning: split_0001: not closed (recorder killed?)" in info.stderr
    assert "Traceback" not in info.stderr
    assert metadata_counts(killed_dir / "split_0000")["/pher/sim_a/step"] == 2 * 5

    episodes = bag("episodes", str(killed_dir))
    assert "sim_a: 2 episodes" in episodes.stdout, episodes.stdout + episodes.stderr
    assert episodes.returncode == 1


def test_refuses_to_overwrite(tmp_path: Path) -> None:
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "x").write_text("")
    from tests.pher_msgs_py.tools.cli import run_tool

    result = run_tool("pher_msgs_py.tools.record", [str(tmp_path / "bag")])
    assert result.returncode == 1
    assert result.stderr == f"pher-record: error: {tmp_path / 'bag'}: exists and is not empty, not overwriting\n"


def test_a_folder_that_cannot_be_made_is_one_error_line() -> None:
    """``pher-record /proc/z/bag`` is one error line naming the folder, not a FileNotFoundError traceback."""
    from tests.pher_msgs_py.tools.cli import run_tool

    result = run_tool("pher_msgs_py.tools.record", ["/proc/z/bag"])
    assert result.returncode == 1
    assert (
        result.stderr == "pher-record: error: /proc/z/bag: cannot create or write there (No such file or directory)\n"
    )
