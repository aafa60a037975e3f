"""End to end: a SIGKILLed recorder is respawned, the run goes on, reindex recovers the killed split.

run_stack with ``--record``, every node a real process, real MuJoCo, real DDS. The recorder is SIGKILLed
mid-episode. The run must go on until the respawned recorder records again, then stop cleanly on SIGINT;
supervisor.json counts the respawn; summary.json counts the messages
the recorder missed. After ``pher-bag reindex`` every episode that closed more than one chunk period
before the kill is in the bag, bit for bit equal to what the learner stored; the report names the
incomplete ones; an episode the recorder itself lost records of while it was alive (it can fall behind on
a loaded 2-core machine) must show as a counted gap in the bag's sequence numbers. run_stack removed the shared-memory files the SIGKILLed recorder left in /dev/shm.
"""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray

from pher_learner_node.checkpoint import load_checkpoint
from pher_learner_node.learner.bag_ingest import episodes_from_bags
from pher_msgs_py import LearnerStats, StepRecord
from pher_msgs_py.bag import open_bag_set
from pher_msgs_py.bag.reindex import McapScan, scan_mcap
from pher_msgs_py.qos_profiles import STATS_QOS, STEP_QOS
from pher_msgs_py.shm import clean_zombies, fastdds_files
from pher_msgs_py.tools.record import NODE_NAME as RECORDER_NODE
from pher_msgs_py.topics import LEARNER_STATS_TOPIC, step_topic
from tests.harness.diagnostics import DropReports
from tests.harness.waiting import spin_until
from tests.pher_learner_node.stack.test_run_stack import RUN_STACK, _episode_key, assert_no_orphans, children

pytestmark = [pytest.mark.dds, pytest.mark.slow]
CHUNK_PERIOD_S = 1.0  # the recorder's default
SLACK_S = 0.5


def episodes_in_sequence_gaps(split: Path) -> set[int]:
    """fetch_reach_0's episodes whose records the recorder may have missed: those spanned by a jump in the
    publication sequence numbers stored with each step record (MCAP Message.sequence)."""
    scan = McapScan()
    records = []
    for channel, message in scan_mcap(split / f"{split.name}.mcap", scan):
        if channel.topic == step_topic("fetch_reach_0"):
            record = StepRecord.from_msg(deserialize_message(message.data, Float64MultiArray))
            records.append((message.sequence, record.episode))
    covered: set[int] = set()
    for (sequence, episode), (next_sequence, next_episode) in itertools.pairwise(sorted(records)):
        if next_sequence > sequence + 1:
            covered.update(range(episode, next_episode + 1))
    return covered


def respawn_received(log: Path, topic: str) -> bool:
    """Whether the recorder's log shows its first respawn receiving ``topic`` (pher-record logs each topic's first)."""
    parts = log.read_text(errors="replace").split("===== respawn 1 =====") if log.is_file() else []
    return len(parts) == 2 and f"first message on {topic}" in parts[1]


def test_killed_recorder_is_respawned_and_reindex_recovers_its_split(ros_node: Any, spawn: Any, tmp_path: Path) -> None:
    node = ros_node
    run_dir, bag = tmp_path / "run", tmp_path / "bag"
    # More epochs than the test needs: it stops the run itself (SIGINT) once the respawned recorder has
    # received a step record. A respawned recorder that has received nothing has nothing to count the missed
    # messages against; a run that ended first (1 epoch, 13 s, idle; then 3 epochs beside a grid) failed CI twice.
    stack_argv = [sys.executable, RUN_STACK, "--env", "FetchReach-v4", "--epochs", "20", "--num-sims", "1",
                  "--out", str(run_dir), "--record", str(bag), "--no-progress", "--no-plot"]  # fmt: skip
    shm_before = fastdds_files()
    stack = spawn(stack_argv, "run_stack")
    stats: list[LearnerStats] = []
    node.create_subscription(
        Float64MultiArray, LEARNER_STATS_TOPIC, lambda m: stats.append(LearnerStats.from_msg(m)), STATS_QOS
    )
    closed_at: dict[int, float] = {}
    last_step: list[int] = []

    def on_step(message: Float64MultiArray) -> None:
        record = StepRecord.from_msg(message)
        last_step.append(record.step)
        if record.done:
            closed_at.setdefault(record.episode, time.time())

    step = step_topic("fetch_reach_0")
    node.create_subscription(Float64MultiArray, step, on_step, STEP_QOS)
    reports = DropReports(node)
    recorder_log = run_dir / "logs" / "recorder.log"
    recording_since: list[float] = []

    def settled_episodes() -> int:
        """Episodes closed after this test saw the recorder receive steps, more than a chunk period (+ slack) ago:
        the ones the bag must hold after the kill."""
        log_file = recorder_log.is_file() and not recording_since
        if log_file and f"first message on {step}" in recorder_log.read_text(errors="replace"):
            recording_since.append(time.time())
        if not recording_since:
            return 0
        settled_before = time.time() - CHUNK_PERIOD_S - SLACK_S
        return sum(recording_since[0] < t < settled_before for t in closed_at.values())

    spin_until(
        node, lambda: bool(stats) and stats[-1].episodes_stored >= 5, 240.0, "the learner stored 5 episodes",
        processes=[stack],
    )  # fmt: skip
    spin_until(
        node, lambda: settled_episodes() >= 3, 120.0, "3 recorded episodes a chunk period old", processes=[stack]
    )
    spin_until(
        node, lambda: bool(last_step) and 10 <= last_step[-1] <= 40, 60.0, "a step in the middle of an episode",
        describe=lambda: last_step[-20:],
    )  # fmt: skip
    recorder_pid = children(run_dir)["recorder"]["pid"]
    os.kill(recorder_pid, signal.SIGKILL)
    killed_at = time.time()
    cut_episode = max(closed_at) + 1  # the episode in progress at the kill
    spin_until(node, lambda: children(run_dir)["recorder"]["respawns"] >= 1, 30.0, "the recorder's respawn")
    spin_until(
        node, lambda: respawn_received(recorder_log, step_topic("fetch_reach_0")), 120.0,
        "the respawned recorder receives steps", describe=lambda: recorder_log.read_text(errors="replace")[-3000:],
    )  # fmt: skip
    # The respawned recorder's 1 Hz /diagnostics carry its missed count to run_stack: two such reports here, so
    # run_stack (subscribed since its start) has had the first one a second before the stop.
    respawned = children(run_dir)["recorder"]["pid"]

    first_missed_report: list[int] = []

    def missed_reported_twice() -> bool:
        if not first_missed_report and reports.dropped(RECORDER_NODE, respawned, step) > 0:
            first_missed_report.append(reports.count(RECORDER_NODE, respawned))
        return bool(first_missed_report) and reports.count(RECORDER_NODE, respawned) > first_missed_report[0]

    spin_until(node, missed_reported_twice, 30.0, "two reports of the respawned recorder's missed messages")
    stack.send(signal.SIGINT)
    code = stack.wait(timeout=400)
    assert code == 0, stack.log()[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["reason"] == "interrupted" and summary["respawns"]["recorder"] == 1
    recorder = children(run_dir)["recorder"]
    assert recorder["exit_codes"][0] == -signal.SIGKILL and len(recorder["pids"]) == 2
    missed = summary["dropped_messages"].get("pher_recorder", {})
    assert missed.get(step_topic("fetch_reach_0"), 0) > 0, summary["dropped_messages"]

    info = subprocess.run(
        [sys.executable, "-m", "pher_msgs_py.tools.bag", "info", str(bag)], capture_output=True, text=True
    )
    assert info.returncode == 1 and "not closed" in info.stdout and "pher-bag reindex" in info.stdout, info.stdout
    result = subprocess.run(
        [sys.executable, "-m", "pher_msgs_py.tools.bag", "reindex", str(bag)], capture_output=True, text=True
    )
    assert result.returncode == 0 and "split_0000: recovered" in result.stdout, result.stdout + result.stderr
    print(result.stdout)
    last_on_disk = max(m.t_ns for m in open_bag_set(bag / "split_0000").messages()) / 1e9
    print(f"loss window at SIGKILL: {killed_at - last_on_disk:.3f} s (chunk period {CHUNK_PERIOD_S} s)")
    assert killed_at - last_on_disk <= CHUNK_PERIOD_S + SLACK_S

    recorded = episodes_from_bags([bag], strict=True)  # what train_local --from-bag reads
    in_bag = {e.episode_id: e for e in recorded.episodes if e.sim_id == "fetch_reach_0"}
    buffer = load_checkpoint(run_dir / "checkpoint.pt")["core"]["replay"]["buffer"]
    live = {
        _episode_key(buffer["observation"][i], buffer["achieved_goal"][i], buffer["action"][i])
        for i in range(int(buffer["size"]))
    }
    first_recorded = min(in_bag)
    must_have = {e for e, t in closed_at.items() if t < killed_at - CHUNK_PERIOD_S - SLACK_S and e >= first_recorded}
    assert len(must_have) >= 3, (sorted(closed_at), first_recorded)
    # Each is in the bag, unless the recorder itself, live, fell behind and lost records of it (a 2-core machine
    # running sims, policy, learner and recorder): then the bag's sequence numbers show that counted gap.
    missing = must_have - set(in_bag)
    assert missing <= episodes_in_sequence_gaps(bag / "split_0000"), (sorted(missing), summary["dropped_messages"])
    assert len(missing) <= len(must_have) // 2, sorted(missing)
    # bit for bit what the learner stored. The learner may have started listening after the sims (a loaded
    # machine: its imports take long), so the first episodes may be in the bag only: a prefix of the ids.
    present = sorted(must_have - missing)
    stored = [
        e for e in present
        if _episode_key(in_bag[e].episode.observation, in_bag[e].episode.achieved_goal, in_bag[e].episode.action)
        in live
    ]  # fmt: skip
    assert len(stored) >= 1 and present[-len(stored) :] == stored, (present, stored)
    # the loss report names the episode the kill cut (unless none of its steps reached the disk)
    incomplete = {
        int(line.split(" episode ")[1].split(":")[0])
        for line in result.stdout.splitlines()
        if "fetch_reach_0 episode" in line
    }
    assert cut_episode not in in_bag
    assert not (incomplete & set(in_bag))
    # the SIGKILLed recorder's shared-memory files are gone: nothing new in /dev/shm is unowned (other
    # processes on the machine may add live ones meanwhile; test_shm_cleanup counts exactly, in a private one)
    assert summary["shm_cleaned"]["files"] >= 1, summary["shm_cleaned"]
    # (A lock-less port may still be mapped by this test's own participant when run_stack cleans, and be let go
    # later: only the zombies of dead owners, whose lock files are free, are run_stack's to remove here.)
    leftovers = clean_zombies(keep=shm_before, min_age_s=0.0, dry_run=True)
    assert [name for name in leftovers.removed if name.endswith(("_el", "_sl"))] == [], leftovers
    assert_no_orphans(run_dir)
