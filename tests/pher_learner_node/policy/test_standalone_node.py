"""The standalone policy node (``policy_file:=``) over real DDS, and evaluate.py end to end: a FetchReach policy
trained in the test, exported to ONNX, driving real sims; bad files and mismatched sims refused up front."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from std_msgs.msg import Float64MultiArray

from pher_learner_node.policy.export import export_checkpoint
from pher_learner_node.policy.file import load_policy_file, sha256_of
from pher_msgs_py import StepRecord, qos_profiles, topics
from tests.harness.processes import NodeProcess, spin_until, wait_for_publishers

REPOSITORY = Path(__file__).resolve().parents[3]
EVALUATE = str(REPOSITORY / "scripts" / "evaluate.py")


@pytest.fixture(scope="module")
def short_onnx(short_checkpoint: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("standalone") / "policy.onnx"
    export_checkpoint(short_checkpoint, out)
    return out


def sim_args(env_id: str, sim_id: str, seed: int = 0) -> list[str]:
    return [sys.executable, "-m", "pher_sim_node", "--ros-args", "-r", f"__node:=sim_{sim_id}",
            "-p", f"env_id:={env_id}", "-p", f"sim_id:={sim_id}", "-p", f"seed:={seed}"]  # fmt: skip


def policy_args(policy_file: Path | str, sim_ids: str) -> list[str]:
    return [sys.executable, "-m", "pher_learner_node.policy.node", "--ros-args",
            "-p", f"policy_file:={policy_file}", "-p", f"sim_ids:={sim_ids}"]  # fmt: skip


@pytest.mark.dds
@pytest.mark.timeout(90)
def test_standalone_node_drives_a_sim_with_the_onnx_policys_actions(
    short_onnx: Path, spawn: Callable[..., NodeProcess], ros_node: Any
) -> None:
    """Every command is the ONNX policy's deterministic action for the record it answers, from a node that
    never loads torch. The node is started without ``eval_sim_ids``, which it must not need (no
    ParameterUninitializedException)."""
    records: list[StepRecord] = []
    ros_node.create_subscription(Float64MultiArray, topics.step_topic("standalone"),
                                 lambda m: records.append(StepRecord.from_msg(m)), qos_profiles.STEP_QOS)  # fmt: skip
    sim = spawn(sim_args("FetchReach-v4", "standalone"), "sim")
    wait_for_publishers(ros_node, [topics.spec_topic("standalone")], 30.0, [sim])
    policy = spawn(policy_args(short_onnx, "[standalone]"), "policy")
    assert spin_until(ros_node, lambda: sum(r.truncated for r in records) >= 2, 60.0), policy.log()[-2000:]
    assert "standalone: onnx policy" in policy.log()
    assert checked_actions(records, load_policy_file(short_onnx).actor) >= 90
    maps = Path(f"/proc/{policy.pid}/maps").read_text()
    assert "libtorch" not in maps and "libc10" not in maps  # an ONNX policy node runs without torch
    assert policy.stop() == 0


def checked_actions(records: list[StepRecord], actor: Any) -> int:
    """Each applied action is exactly the deterministic ONNX action for the record before it; returns how many."""
    by_key = {(r.episode, r.step): r for r in records}
    checked = 0
    for (episode, step), record in by_key.items():
        following = by_key.get((episode, step + 1))
        if following is None:
            continue
        expected = actor(record.observation[None], record.desired_goal[None])[0].astype(np.float64)
        np.testing.assert_array_equal(following.action, expected)  # exactly the deterministic ONNX action
        checked += 1
    return checked


@pytest.mark.dds
@pytest.mark.timeout(90)
def test_standalone_node_drives_the_envs_of_a_batch_process(
    short_onnx: Path, spawn: Callable[..., NodeProcess], ros_node: Any
) -> None:
    """A deployed ONNX policy serves a sim process stepping two envs: one command batch per step batch, each
    env's actions exactly the policy's."""
    from rclpy.serialization import deserialize_message

    from pher_msgs_py import batch

    per_sim: dict[str, list[StepRecord]] = {"deploy_0": [], "deploy_1": []}

    def on_batch(raw: bytes) -> None:
        for sim_id, record in batch.decode_steps(deserialize_message(raw, Float64MultiArray)):
            per_sim[sim_id].append(record)

    ros_node.create_subscription(Float64MultiArray, topics.step_batch_topic("deploy_b"), on_batch, qos_profiles.STEP_QOS,
                                 raw=True)  # fmt: skip
    sim = spawn([*sim_args("FetchReach-v4", "deploy_b"), "-p", "batch_sim_ids:=[deploy_0, deploy_1]"], "sim")
    wait_for_publishers(ros_node, [topics.step_batch_topic("deploy_b")], 30.0, [sim])
    policy = spawn(policy_args(short_onnx, "[deploy_0, deploy_1]"), "policy")

    def two_episodes_each() -> bool:
        return all(sum(r.truncated for r in records) >= 2 for records in per_sim.values())

    assert spin_until(ros_node, two_episodes_each, 60.0), policy.log()[-2000:]
    assert "through batch deploy_b" in policy.log()
    actor = load_policy_file(short_onnx).actor
    assert all(checked_actions(records, actor) >= 90 for records in per_sim.values())
    assert policy.stop() == 0


@pytest.mark.dds
@pytest.mark.timeout(90)
def test_a_sim_that_does_not_match_the_file_is_refused_before_any_command(
    short_onnx: Path, spawn: Callable[..., NodeProcess], ros_node: Any
) -> None:
    records: list[StepRecord] = []
    ros_node.create_subscription(Float64MultiArray, topics.step_topic("push"),
                                 lambda m: records.append(StepRecord.from_msg(m)), qos_profiles.STEP_QOS)  # fmt: skip
    sim = spawn(sim_args("FetchPush-v4", "push"), "sim")
    wait_for_publishers(ros_node, [topics.spec_topic("push")], 30.0, [sim])
    policy = spawn(policy_args(short_onnx, "[push]"), "policy")
    assert policy.wait(timeout=60) == 2, policy.log()[-2000:]
    errors = [line for line in policy.log().splitlines() if line.startswith("pher_policy_node: error:")]
    assert len(errors) == 1 and "policy env_id is 'FetchReach-v4' but sim push has 'FetchPush-v4'" in errors[0]
    # the sim republishes its step 0 while it waits: two more after the policy's exit, on the one ordered step
    # stream, so a step 1 (a command the sim got) would have come before them
    seen = len(records)
    spin_until(ros_node, lambda: len(records) >= seen + 2, 30.0, "two more step records of the sim", processes=[sim])
    assert all(r.step == 0 for r in records)  # the sim never got a command


@pytest.mark.parametrize(
    ("policy_file", "message"),
    [("/nonexistent/policy.onnx", "no policy file at /nonexistent/policy.onnx"),
     (str(REPOSITORY / "README.md"), "corrupted or not a torch file")],
)  # fmt: skip
def test_a_bad_policy_file_ends_the_node_with_exit_2_and_one_line(policy_file: str, message: str) -> None:
    result = subprocess.run(policy_args(policy_file, "[x]"), capture_output=True, text=True, timeout=60)
    assert result.returncode == 2, result.stderr[-2000:]
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pher_policy_node: error: ") and message in lines[0], lines


def evaluate(*args: str, cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, EVALUATE, *args, "--no-progress"], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd)  # fmt: skip


def test_evaluate_refuses_bad_input_with_one_line(short_onnx: Path, tmp_path: Path) -> None:
    for args, message in (
        ([str(tmp_path / "absent.onnx")], "POLICY .*absent.onnx: no such file"),
        ([str(short_onnx), "--env", "FetchPush-v9"], "env_id 'FetchPush-v9' is not a supported goal environment"),
        ([str(short_onnx), "--env", "FetchPush-v4"], "--env FetchPush-v4: the policy was trained on FetchReach-v4"),
        ([str(short_onnx), "--episodes", "0"], "--episodes must be >= 1"),
        ([str(short_onnx), "--out", "/proc/x"], "--out /proc/x: cannot create or write"),
        ([str(short_onnx), "--out", str(tmp_path / "o"), "--render", str(tmp_path / "a.png")], "must end in .gif"),
    ):
        result = evaluate(*args, cwd=tmp_path)
        assert result.returncode == 2, result.stderr[-2000:]
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("evaluate.py: error: "), result.stderr[-2000:]
        import re

        assert re.search(message, lines[0]), lines[0]
    assert not (tmp_path / "runs").exists()


@pytest.mark.slow
@pytest.mark.dds
@pytest.mark.timeout(600)  # ~70 s idle, including the training fixture; far longer on a loaded machine
def test_evaluate_a_trained_fetch_reach_policy_over_ros(reach_checkpoint: Path, tmp_path: Path) -> None:
    """Train (fixture) → export → evaluate the ONNX file and the checkpoint over ROS, with a recording and a GIF."""
    onnx = tmp_path / "reach.onnx"
    export_checkpoint(reach_checkpoint, onnx)
    out, bag, gif = tmp_path / "eval_onnx", tmp_path / "bag", tmp_path / "eval.gif"
    result = evaluate(str(onnx), "--episodes", "10", "--num-sims", "2", "--seed", "3", "--out", str(out),
                      "--record", str(bag), "--render", str(gif), cwd=tmp_path, timeout=200)  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    document = json.loads((out / "eval.json").read_text())
    assert document["episodes"] == 10 and document["env_id"] == "FetchReach-v4"
    assert document["policy_sha256"] == sha256_of(onnx) and document["policy_kind"] == "onnx"
    assert document["success_rate"] >= 0.8, document
    low, high = document["success_rate_95"]
    assert low <= document["success_rate"] <= high
    assert -50.0 <= document["mean_return"] <= 0.0 and 1 <= document["mean_episode_length"] <= 50
    assert sorted({e["sim_id"] for e in document["per_episode"]}) == ["fetch_reach_eval0", "fetch_reach_eval1"]
    assert "success rate" in result.stdout and "95 % interval" in result.stdout
    assert gif.is_file() and gif.stat().st_size > 0
    assert (bag / "metadata.yaml").is_file() or any(bag.rglob("metadata.yaml"))
    # the checkpoint itself is a policy file too: same seeds, the same episodes are counted
    again = evaluate(str(reach_checkpoint), "--episodes", "10", "--num-sims", "2", "--seed", "3", "--out",
                     str(tmp_path / "eval_checkpoint"), cwd=tmp_path, timeout=200)  # fmt: skip
    assert again.returncode == 0, again.stderr[-3000:]
    second = json.loads((tmp_path / "eval_checkpoint" / "eval.json").read_text())
    assert second["policy_kind"] == "checkpoint" and second["success_rate"] >= 0.8
    expected = [(f"fetch_reach_eval{sim}", episode) for sim in (0, 1) for episode in range(5)]
    for result in (document, second):  # each sim's first 5 episodes, none missed (the policy starts last)
        assert [(e["sim_id"], e["episode"]) for e in result["per_episode"]] == expected
        assert result["skipped_partial_episodes"] == 0
