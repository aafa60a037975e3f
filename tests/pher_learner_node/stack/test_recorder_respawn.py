"""Issue 16 end to end: a SIGKILLed recorder is respawned, the run finishes, reindex recovers the killed split.

run_stack with ``--record``, every node a real process, real MuJoCo, real DDS. The recorder is SIGKILLed
mid-episode. The run must finish; supervisor.json counts the respawn; summary.json counts the messages
the recorder missed. After ``pher-bag reindex`` every episode that closed more than one chunk period
before the kill is in the bag, bit for bit equal to what the learner stored; the report names the
incomplete ones. Where the machine allows a private /dev/shm (``unshare -m`` as root), the stack runs in
one, and the number of Fast DDS files in it after the run equals the number before it (0): run_stack
removed what its SIGKILLed children left.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from std_msgs.msg import Float64MultiArray

from pher_learner_node.bag_ingest import episodes_from_bags
from pher_learner_node.checkpoint import load_checkpoint
from pher_msgs_py import LearnerStats, StepRecord
from pher_msgs_py.topics import LEARNER_STATS_TOPIC, STATS_QOS, STEP_QOS, step_topic
from tests.harness.processes import spin_until
from tests.pher_learner_node.stack.test_run_stack import RUN_STACK, _episode_key, assert_no_orphans, children

pytestmark = [pytest.mark.dds, pytest.mark.slow]
CHUNK_PERIOD_S = 1.0  # the recorder's default
SLACK_S = 0.5


def _private_shm_works() -> bool:
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        return False
    probe = subprocess.run(
        ["unshare", "-m", "--propagation", "private", "sh", "-c", "mount -t tmpfs tmpfs /dev/shm"],
        capture_output=True,
    )
    return probe.returncode == 0


@pytest.fixture
def udp_ros_node(monkeypatch: pytest.MonkeyPatch) -> Iterator[Any]:
    """The test's node on UDP only, so it reaches a stack whose /dev/shm is private (shared memory is not shared)."""
    import rclpy
    from rclpy.context import Context

    monkeypatch.setenv("FASTDDS_BUILTIN_TRANSPORTS", "UDPv4")
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node("pher_test_recorder_respawn", context=context)
    try:
        yield node
    finally:
        from tests.harness.processes import release_executor

        release_executor(node)
        node.destroy_node()
        context.try_shutdown()


def test_killed_recorder_is_respawned_and_reindex_recovers_its_split(udp_ros_node: Any, spawn: Any, tmp_path: Path) -> None:
    node = udp_ros_node
    run_dir, bag = tmp_path / "run", tmp_path / "bag"
    stack_argv = [sys.executable, RUN_STACK, "--env", "FetchReach-v4", "--epochs", "2", "--num-sims", "1",
                  "--out", str(run_dir), "--record", str(bag), "--no-progress", "--no-plot"]  # fmt: skip
    private_shm = _private_shm_works()
    if private_shm:
        shm_log = tmp_path / "shm_counts.txt"
        script = (
            "mount -t tmpfs tmpfs /dev/shm || exit 97; echo before $(ls -A /dev/shm | wc -l) > \"$1\"; "
            'shift; "$@"; rc=$?; echo after $(ls -A /dev/shm | wc -l) >> "$SHM_LOG"; ls -A /dev/shm >> "$SHM_LOG"; exit $rc'
        )
        argv = ["unshare", "-m", "--propagation", "private", "sh", "-c", script, "sh", str(shm_log), *stack_argv]
        stack = spawn(argv, "run_stack", env={**os.environ, "SHM_LOG": str(shm_log)})
    else:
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

    node.create_subscription(Float64MultiArray, step_topic("fetch_reach_0"), on_step, STEP_QOS)
    assert spin_until(node, lambda: bool(stats) and stats[-1].episodes_stored >= 8, 150.0), stack.log()[-3000:]
    assert spin_until(node, lambda: bool(last_step) and 10 <= last_step[-1] <= 40, 60.0), last_step[-20:]
    recorder_pid = children(run_dir)["recorder"]["pid"]
    os.kill(recorder_pid, signal.SIGKILL)
    killed_at = time.time()
    cut_episode = max(closed_at) + 1  # the episode in progress at the kill
    assert spin_until(node, lambda: children(run_dir)["recorder"]["respawns"] >= 1, 30.0)
    code = stack.wait(timeout=300)
    assert code == 0, stack.log()[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["reason"] == "finished" and summary["respawns"]["recorder"] == 1
    recorder = children(run_dir)["recorder"]
    assert recorder["exit_codes"][0] == -signal.SIGKILL and len(recorder["pids"]) == 2
    missed = summary["dropped_messages"].get("pher_recorder", {})
    assert missed.get(step_topic("fetch_reach_0"), 0) > 0, summary["dropped_messages"]

    info = subprocess.run([sys.executable, "-m", "pher_msgs_py.tools.bag", "info", str(bag)], capture_output=True, text=True)
    assert info.returncode == 1 and "not closed" in info.stdout and "pher-bag reindex" in info.stdout, info.stdout
    result = subprocess.run([sys.executable, "-m", "pher_msgs_py.tools.bag", "reindex", str(bag)], capture_output=True, text=True)
    assert result.returncode == 0 and "split_0000: recovered" in result.stdout, result.stdout + result.stderr
    print(result.stdout)

    recorded = episodes_from_bags([bag], strict=True)  # what train_local --from-bag reads
    in_bag = {e.episode_id: e for e in recorded.episodes if e.sim_id == "fetch_reach_0"}
    buffer = load_checkpoint(run_dir / "checkpoint.pt")["core"]["replay"]["buffer"]
    live = {
        _episode_key(buffer["observation"][i], buffer["achieved_goal"][i], buffer["action"][i])
        for i in range(int(buffer["size"]))
    }
    first_recorded = min(in_bag)
    must_have = {e for e, t in closed_at.items() if t < killed_at - CHUNK_PERIOD_S - SLACK_S and e >= first_recorded}
    assert len(must_have) >= 5, (sorted(closed_at), first_recorded)
    assert must_have <= set(in_bag), sorted(must_have - set(in_bag))
    for episode_id in must_have:
        episode = in_bag[episode_id].episode
        assert _episode_key(episode.observation, episode.achieved_goal, episode.action) in live, episode_id
    # the loss report names the episode the kill cut (unless none of its steps reached the disk)
    incomplete = {int(line.split(" episode ")[1].split(":")[0]) for line in result.stdout.splitlines() if "fetch_reach_0 episode" in line}
    assert cut_episode not in in_bag
    assert not (incomplete & set(in_bag))
    if private_shm:
        counts = shm_log.read_text().split("\n")
        assert counts[0] == "before 0" and counts[1] == "after 0", shm_log.read_text()
    assert_no_orphans(run_dir)
