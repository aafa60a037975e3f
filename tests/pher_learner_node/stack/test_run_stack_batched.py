"""run_stack with training sims packed into one process (``--envs-per-process``): every node a real process,
real MuJoCo, real DDS. The stack learns through the step and command batches, and a SIGKILLed sim process is
respawned, costing only the open episodes of its envs (each dropped, never stored)."""

from __future__ import annotations

import csv
import json
import os
import signal
import sys
from pathlib import Path

import pytest
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray

from pher_msgs_py import LearnerStats, batch
from pher_msgs_py.qos_profiles import STATS_QOS, STEP_QOS
from pher_msgs_py.topics import LEARNER_STATS_TOPIC, step_batch_topic
from tests.harness.processes import spin_until
from tests.pher_learner_node.stack.test_run_stack import assert_clean_stop, assert_no_orphans, children

pytestmark = pytest.mark.dds
ROOT = Path(__file__).resolve().parents[3]
RUN_STACK = str(ROOT / "scripts" / "run_stack.py")


@pytest.mark.slow
@pytest.mark.timeout(480)
def test_packed_sims_learn_and_a_killed_sim_process_costs_only_its_envs_open_episodes(
    ros_node, spawn, tmp_path: Path
) -> None:
    node = ros_node
    stats: list[LearnerStats] = []
    node.create_subscription(
        Float64MultiArray, LEARNER_STATS_TOPIC, lambda m: stats.append(LearnerStats.from_msg(m)), STATS_QOS
    )
    run_dir = tmp_path / "run"
    stack = spawn([sys.executable, RUN_STACK, "--env", "FetchReach-v4", "--epochs", "5", "--num-sims", "2",
                   "--envs-per-process", "2", "--out", str(run_dir), "--no-progress", "--no-plot"], "run_stack")  # fmt: skip
    assert spin_until(node, lambda: bool(stats) and stats[-1].episodes_stored >= 6, 120.0), stack.log()[-3000:]
    assert set(children(run_dir)) >= {"fetch_reach_b0", "fetch_reach_eval"}
    assert "fetch_reach_0" not in children(run_dir)  # both training envs in the one process
    steps: list[dict[str, int]] = []
    node.create_subscription(
        Float64MultiArray, step_batch_topic("fetch_reach_b0"),
        lambda raw: steps.append({sim: r.step for sim, r in batch.decode_steps(deserialize_message(raw, Float64MultiArray))}),
        STEP_QOS, raw=True,
    )  # fmt: skip
    # Kill it mid-episode of both envs (they run in step), as seen on the batch topic.
    assert spin_until(node, lambda: bool(steps) and all(5 <= s <= 40 for s in steps[-1].values()), 60.0), steps[-5:]
    assert set(steps[-1]) == {"fetch_reach_0", "fetch_reach_1"}
    process = children(run_dir)["fetch_reach_b0"]
    os.kill(process["pid"], signal.SIGKILL)
    before = stats[-1]
    assert spin_until(node, lambda: children(run_dir)["fetch_reach_b0"]["respawns"] >= 1, 30.0)
    respawned = children(run_dir)["fetch_reach_b0"]
    assert respawned["exit_codes"] == [-signal.SIGKILL] and respawned["pid"] != process["pid"]
    assert spin_until(node, lambda: stats[-1].episodes_stored >= before.episodes_stored + 4, 90.0), stack.log()[-3000:]
    after = stats[-1]
    # each env's cut episode is a drop (incomplete, or out of order when the first record seen is mid-episode)
    assert after.dropped_incomplete + after.dropped_out_of_order >= before.dropped_episodes + 2, after
    assert after.transitions_stored == 50 * after.episodes_stored == after.env_steps
    code = stack.wait(timeout=360)
    assert code == 0, stack.log()[-3000:]
    # A live packed sim is never taken for gone: the learner looks for its batch topic's publisher (it has no
    # /pher/<sim>/step). Checking the per-sim topic instead would drop both open episodes every 2 s (dozens a run);
    # allowed: the two the kill cut, and two out of order if the respawned sims were heard mid-episode first.
    # take the learner's last stats, delivered while the test waited: run_stack stopped on its report of epoch 5
    spin_until(node, lambda: stats[-1].epoch >= 5, 30.0, "the learner's stats of its last epoch")
    final = stats[-1]
    assert final.dropped_incomplete + final.dropped_out_of_order <= before.dropped_episodes + 4, final
    rows = list(csv.DictReader((run_dir / "progress.csv").read_text().splitlines()))
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3, 4, 5]
    assert float(rows[-1]["test_success"]) >= 0.9, rows
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["reason"] == "finished"
    assert_clean_stop(summary["stop_exit_codes"], run_dir)
    assert_no_orphans(run_dir)


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_an_env_failure_in_a_packed_sim_costs_one_episode_and_is_reported(spawn, tmp_path: Path) -> None:
    """Env 1 of the packed training process fails on its 530th step (mid-episode 10; a fault injected by
    tests/pher_sim_node/fault_site into run_stack's sim processes): the run finishes with no respawn, that one
    episode is dropped, the other env's episodes are kept, and run_stack names the failure, live and in
    summary.json. Before, the failure killed the sim process's lockstep thread, and with it both envs' episodes."""
    run_dir = tmp_path / "run"
    site = ROOT / "tests" / "pher_sim_node" / "fault_site"
    env = dict(os.environ, PHER_TEST_FAULT="1:530:raise_after", PYTHONPATH=f"{site}:{ROOT}")
    # one epoch (2000 env steps, ~1000 per env): env 1 fails near its middle, both envs run on to its end
    stack = spawn([sys.executable, RUN_STACK, "--env", "FetchReach-v4", "--epochs", "1", "--num-sims", "2",
                   "--envs-per-process", "2", "--out", str(run_dir), "--no-progress", "--no-plot"], "run_stack", env=env)  # fmt: skip
    code = stack.wait(timeout=240)
    log = stack.log()
    assert code == 0, log[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["reason"] == "finished" and summary["env_failures"] == {"fetch_reach_1": 1}, summary
    assert set(summary["respawns"].values()) == {0}, summary["respawns"]
    assert summary["dropped_episodes"] >= 1, summary
    assert "run_stack: env failure in fetch_reach_1, its episode abandoned:" in log and "InjectedFaultError" in log, log
    sim_log = (run_dir / "logs" / "fetch_reach_b0.log").read_text()
    assert "fetch_reach_1: env failed on the step from (10, 29)" in sim_log and "episode 10 abandoned" in sim_log
    rows = list(csv.DictReader((run_dir / "progress.csv").read_text().splitlines()))
    assert [int(r["epoch"]) for r in rows] == [1] and int(rows[0]["env_steps"]) == 2000
    assert_clean_stop(summary["stop_exit_codes"], run_dir)
    assert_no_orphans(run_dir)
