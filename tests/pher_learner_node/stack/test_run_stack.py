"""scripts/run_stack.py end to end: every node a real process, real MuJoCo, real DDS.

- The quick demo learns: FetchReach-v4, 5 epochs, test success >= 0.9 (slow).
- A SIGKILLed training sim is respawned, training goes on, and the episode the crash cut short is
  counted as dropped, never stored; a SIGKILLed policy is respawned and training goes on; Ctrl-C then
  stops everything with exit code 0 and a checkpoint, leaving no process behind.
- A SIGKILLed learner is respawned and resumes from its checkpoint; the run finishes (slow).
"""

from __future__ import annotations

import csv
import json
import os
import signal
import sys
from pathlib import Path

import numpy as np
import pytest
from std_msgs.msg import Float64MultiArray

from pher_learner_node.checkpoint import load_checkpoint
from pher_learner_node.learner.bag_ingest import episodes_from_bags
from pher_msgs_py import LearnerStats, StepRecord
from pher_msgs_py.qos_profiles import STATS_QOS, STEP_QOS
from pher_msgs_py.topics import LEARNER_STATS_TOPIC, step_topic
from tests.harness.processes import alive
from tests.harness.waiting import spin_until, wait_for

pytestmark = pytest.mark.dds
ROOT = Path(__file__).resolve().parents[3]
RUN_STACK = str(ROOT / "scripts" / "run_stack.py")


def children(run_dir: Path) -> dict:
    return json.loads((run_dir / "supervisor.json").read_text())["children"]


def assert_clean_stop(codes: dict[str, int | None], run_dir: Path) -> None:
    """Every node exited 0 on SIGINT; else name it and show the end of its log (a -6 log holds the stacks)."""
    unclean = {name: code for name, code in codes.items() if code != 0}
    logs = {name: (run_dir / "logs" / f"{name}.log").read_text()[-4000:] for name in unclean}
    assert not unclean, (unclean, logs)


def assert_no_orphans(run_dir: Path) -> None:
    pids = [pid for child in children(run_dir).values() for pid in child["pids"]]
    wait_for(
        lambda: not any(alive(pid) for pid in pids), 10.0, "every child of run_stack has exited",
        describe=lambda: [pid for pid in pids if alive(pid)],
    )  # fmt: skip


@pytest.mark.slow
def test_quick_demo_reaches_test_success_0_9_and_its_bag_holds_the_learners_episodes(spawn, tmp_path: Path) -> None:
    """The quick demo (``make run``'s FetchReach, 5 epochs), recorded (``--record``): it reaches test success 0.9
    and stops cleanly; the bag, ingested through the same assembly, gives the learner's own episodes bit for bit."""
    run_dir, bag_dir = tmp_path / "run", tmp_path / "bag"
    stack = spawn([sys.executable, RUN_STACK, "--env", "FetchReach-v4", "--epochs", "5", "--out", str(run_dir),
                   "--record", str(bag_dir), "--no-progress"], "run_stack")  # fmt: skip
    code = stack.wait(timeout=420)
    assert code == 0, stack.log()[-3000:]
    rows = list(csv.DictReader(Path(run_dir / "progress.csv").read_text().splitlines()))
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3, 4, 5]
    assert float(rows[-1]["test_success"]) >= 0.9, rows
    assert int(rows[-1]["env_steps"]) == 10_000 and int(rows[-1]["test_episodes"]) == 10
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["reason"] == "finished"
    assert_clean_stop(summary["stop_exit_codes"], run_dir)
    for name in ("checkpoint.pt", "success.png", "params.yaml", "run_config.json", "logs/learner.log",
                 "logs/policy.log", "logs/fetch_reach_0.log", "logs/fetch_reach_eval.log"):  # fmt: skip
        assert (run_dir / name).is_file(), name
    assert len(list((run_dir / "tensorboard").glob("events.out.tfevents.*"))) == 1  # the learner's event file
    assert_no_orphans(run_dir)

    buffer = load_checkpoint(run_dir / "checkpoint.pt")["core"]["replay"]["buffer"]
    live = {
        _episode_key(buffer["observation"][i], buffer["achieved_goal"][i], buffer["action"][i])
        for i in range(int(buffer["size"]))
    }
    result = episodes_from_bags([bag_dir], strict=True)
    recorded = {
        _episode_key(e.episode.observation, e.episode.achieved_goal, e.episode.action)
        for e in result.episodes
        if "eval" not in e.sim_id
    }
    assert len(live) >= 10
    common = live & recorded
    # The recorder discovers topics within ~0.5 s of their appearance, so at most the very first episode may
    # be missing from the bag. The bag holds more than the learner stored: the sims run on while the learner
    # works through its per-epoch budget, and episodes beyond it (the backlog at the end) are not stored.
    assert len(live - recorded) <= 1, (len(live), len(recorded), len(common))
    assert any("eval" in e.sim_id for e in result.episodes), "the eval sim's episodes are recorded too"


def test_killed_sim_is_respawned_and_its_cut_episode_dropped(ros_node, spawn, tmp_path: Path) -> None:
    node = ros_node
    stats: list[LearnerStats] = []
    node.create_subscription(
        Float64MultiArray, LEARNER_STATS_TOPIC, lambda m: stats.append(LearnerStats.from_msg(m)), STATS_QOS
    )
    run_dir = tmp_path / "run"
    stack = spawn([sys.executable, RUN_STACK, "--env", "FetchReach-v4", "--epochs", "50", "--num-sims", "1",
                   "--out", str(run_dir), "--no-progress", "--no-plot"], "run_stack")  # fmt: skip
    assert spin_until(node, lambda: bool(stats) and stats[-1].episodes_stored >= 3, 90.0), stack.log()[-3000:]
    # Kill it mid-episode, as seen on its step topic (a kill between two episodes would cut nothing).
    last_step: list[int] = []
    node.create_subscription(
        Float64MultiArray,
        step_topic("fetch_reach_0"),
        lambda m: last_step.append(StepRecord.from_msg(m).step),
        STEP_QOS,
    )
    assert spin_until(node, lambda: bool(last_step) and 5 <= last_step[-1] <= 40, 60.0), last_step[-20:]
    sim_pid = children(run_dir)["fetch_reach_0"]["pid"]
    os.kill(sim_pid, signal.SIGKILL)
    before = stats[-1]
    # respawned by the supervisor, counted in supervisor.json
    spin_until(node, lambda: children(run_dir)["fetch_reach_0"]["respawns"] >= 1, 30.0, "the sim's respawn")
    sim = children(run_dir)["fetch_reach_0"]
    assert sim["respawns"] == 1 and sim["exit_codes"] == [-signal.SIGKILL] and sim["pid"] != sim_pid
    # training goes on with the new sim, and the cut episode is a drop, not a stored episode
    assert spin_until(node, lambda: stats[-1].episodes_stored >= before.episodes_stored + 3, 60.0), stack.log()[-3000:]
    after = stats[-1]
    # Dropped as incomplete when the learner sees the new sim's step 0 or its new spec first, as out of
    # order when the first new record it sees is mid-episode (records sent before discovery are lost).
    assert after.dropped_incomplete + after.dropped_out_of_order >= before.dropped_episodes + 1, after
    assert after.updates > before.updates
    assert after.transitions_stored == 50 * after.episodes_stored == after.env_steps
    # the policy too: the lockstep sims wait (republishing their step) and the respawned policy answers
    policy_pid = children(run_dir)["policy"]["pid"]
    os.kill(policy_pid, signal.SIGKILL)
    assert spin_until(node, lambda: children(run_dir)["policy"]["respawns"] == 1, 30.0)
    stored = stats[-1].episodes_stored
    # 120 s: under the parallel CI load, one run can need more than 60 s (the respawned policy imports
    # torch and waits for the latched weights while the sims republish after their step timeout)
    assert spin_until(node, lambda: stats[-1].episodes_stored >= stored + 3, 120.0), stack.log()[-3000:]
    assert stats[-1].transitions_stored == 50 * stats[-1].episodes_stored
    # Ctrl-C: everything stops cleanly, the learner writes its checkpoint, exit code 0
    stack.send(signal.SIGINT)
    assert stack.wait(timeout=90) == 0, stack.log()[-3000:]
    assert_clean_stop(json.loads((run_dir / "supervisor.json").read_text())["stop_exit_codes"], run_dir)
    assert (run_dir / "checkpoint.pt").is_file()
    assert json.loads((run_dir / "summary.json").read_text())["reason"] == "interrupted"
    assert_no_orphans(run_dir)


def _progress_rows(run_dir: Path) -> list[dict[str, str]]:
    path = run_dir / "progress.csv"
    return list(csv.DictReader(path.read_text().splitlines())) if path.is_file() else []


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_a_killed_learner_is_respawned_and_resumes_from_its_checkpoint(spawn, tmp_path: Path) -> None:
    """A SIGKILLed learner is respawned with ``resume:=true``: it continues from its last checkpoint (the rows of
    the epochs it holds are kept as they were), and the run ends at its last epoch, each epoch written once,
    with the env steps of every epoch. (Until now only the respawned argv was tested.)"""
    run_dir = tmp_path / "run"
    # epochs of 3 cycles (600 env steps, 2 test episodes): what is checked is the respawn and the resume
    stack = spawn([sys.executable, RUN_STACK, "--env", "FetchReach-v4", "--epochs", "4", "--num-sims", "1",
                   "--train.cycles_per_epoch", "3", "--train.test_episodes", "2",
                   "--out", str(run_dir), "--no-progress", "--no-plot"], "run_stack")  # fmt: skip
    checkpoint = run_dir / "checkpoint.pt"

    def checkpoint_epoch() -> int:
        return int(load_checkpoint(checkpoint)["loop"]["epoch"]) if checkpoint.is_file() else 0

    wait_for(
        lambda: checkpoint_epoch() >= 1, 240.0, "the learner's checkpoint of epoch 1", processes=[stack], interval=0.5
    )
    saved = checkpoint_epoch()  # written atomically: a later one can only hold more epochs
    before = _progress_rows(run_dir)
    assert saved >= 1 and len(before) >= saved, stack.log()[-3000:]
    learner_pid = children(run_dir)["learner"]["pid"]
    os.kill(learner_pid, signal.SIGKILL)
    assert stack.wait(timeout=300) == 0, stack.log()[-3000:]
    learner = children(run_dir)["learner"]
    assert learner["respawns"] == 1 and learner["exit_codes"][0] == -signal.SIGKILL, learner
    rows = _progress_rows(run_dir)
    assert [int(row["epoch"]) for row in rows] == [1, 2, 3, 4]
    # An epoch's row may be written before the checkpoint that holds it: a resumed learner evaluates it again.
    assert rows[:saved] == before[:saved], "the epochs of the checkpoint are kept as they were"
    steps = [int(row["env_steps"]) for row in rows]
    assert steps == [steps[0] * (k + 1) for k in range(4)], steps
    log = (run_dir / "logs" / "learner.log").read_text().split("===== respawn 1 =====")
    resumed = [line for line in log[-1].splitlines() if "resumed at epoch" in line]
    assert len(log) == 2 and resumed, log[-1][-3000:]
    assert int(resumed[0].split("resumed at epoch ")[1].split(",")[0]) >= saved, resumed
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["reason"] == "finished" and summary["epoch"] == 4, summary
    assert_clean_stop(summary["stop_exit_codes"], run_dir)
    assert_no_orphans(run_dir)


def _episode_key(observation: np.ndarray, achieved_goal: np.ndarray, action: np.ndarray) -> bytes:
    return b"".join(np.ascontiguousarray(a, dtype=np.float32).tobytes() for a in (observation, achieved_goal, action))
