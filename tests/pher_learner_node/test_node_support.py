"""node_support: a learner or policy node given a bad parameter ends with one line and exit code 2.

A parameter out of range (ConfigError) or of the wrong type for rclpy (ParameterException) ends the learner
node, and a wrong-typed one the policy node, with one error line and exit code 2, a config error that a
supervisor reports instead of respawning (a traceback and exit code 1 would be respawned, failing the same way).

The learner node started with ``resume:=true`` and no ``out_dir``, or an ``out_dir`` without a readable
checkpoint, likewise ends with one error line and exit code 2, not a ValueError or CheckpointError traceback.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

NODES = {"learner": ("pher_learner_node.learner.node", "pher_learner_node"),
         "policy": ("pher_learner_node.policy.node", "pher_policy_node")}  # fmt: skip
OUT_OF_RANGE = ("replay.alpha:=-3.0", "replay.alpha: must be a finite number in [0.0, 10.0], got -3.0")
WRONG_TYPE = ("network.hidden_size:=1.5", "Trying to set parameter 'network.hidden_size' to '1.5'")
CASES = [("learner", *OUT_OF_RANGE), ("learner", *WRONG_TYPE),
         ("learner", "checkpoint_period_s:=soon", "Trying to set parameter 'checkpoint_period_s' to 'soon'"),
         ("policy", *OUT_OF_RANGE), ("policy", *WRONG_TYPE),
         ("policy", "wait_for_learner:=maybe", "Trying to set parameter 'wait_for_learner' to 'maybe'"),
         # the nodes' own parameters (each one line and exit 2, not a ValueError traceback and exit 1; a zero
         # stats period is refused, not run as a timer with period 0, a busy loop)
         ("policy", "sim_ids:=[BadName]", "parameter sim_ids: sim_id 'BadName' must match"),
         ("policy", "eval_sim_ids:=[x-y]", "parameter eval_sim_ids: sim_id 'x-y' must match"),
         ("policy", "seed:=-1", "parameter seed must be >= 0, got -1"),
         ("policy", "max_backlog_episodes:=-1", "parameter max_backlog_episodes must be >= 0, got -1"),
         ("policy", "stats_period_s:=0.0", "parameter stats_period_s must be a finite number > 0, got 0.0"),
         ("learner", "sim_ids:=[BadName]", "parameter sim_ids: sim_id 'BadName' must match"),
         ("learner", "stats_period_s:=0.0", "parameter stats_period_s must be a finite number > 0, got 0.0"),
         # a run id no sim id can start with is refused (the node would run and never find a sim)
         ("policy", "run_id:=Bad-Run", "parameter run_id 'Bad-Run' must be 1-16 of a-z"),
         ("learner", "run_id:=Bad-Run", "parameter run_id 'Bad-Run' must be 1-16 of a-z"),
         ("learner", "host_label:=Lab-PC", "parameter host_label 'Lab-PC' must be 1-20 of a-z")]  # fmt: skip


def _one_error_line(arguments: list[str], name: str) -> str:
    result = subprocess.run([sys.executable, "-m", *arguments], capture_output=True, text=True, timeout=60)
    assert result.returncode == 2, result.stderr[-2000:]
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{name}: error: "), lines
    return lines[0]


@pytest.mark.parametrize(("node", "parameter", "message"), CASES, ids=[f"{n}-{p.split(':=')[0]}" for n, p, _ in CASES])
def test_a_bad_parameter_ends_the_node_with_exit_2_and_one_line(node: str, parameter: str, message: str) -> None:
    module, name = NODES[node]
    result = subprocess.run([sys.executable, "-m", module, "--ros-args", "-p", parameter],
                            capture_output=True, text=True, timeout=60)  # fmt: skip
    assert result.returncode == 2, result.stderr[-2000:]
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{name}: error: ") and message in lines[0], lines


def test_a_learner_resumed_without_out_dir_ends_with_exit_2_and_one_line() -> None:
    line = _one_error_line(["pher_learner_node.learner.node", "--ros-args", "-p", "resume:=true"], "pher_learner_node")
    assert "resume:=true needs out_dir" in line


@pytest.mark.parametrize("content", [None, b"not a checkpoint"], ids=["missing", "corrupted"])
def test_a_learner_resumed_from_a_folder_without_a_good_checkpoint_ends_with_exit_2(
    tmp_path: Path, content: bytes | None
) -> None:
    if content is not None:
        (tmp_path / "checkpoint.pt").write_bytes(content)
    arguments = ["pher_learner_node.learner.node", "--ros-args", "-p", "resume:=true", "-p", f"out_dir:={tmp_path}"]
    line = _one_error_line(arguments, "pher_learner_node")
    expected = "no checkpoint file at" if content is None else "is corrupted or not a torch file"
    assert expected in line and str(tmp_path) in line


def test_a_learner_for_an_env_this_stack_does_not_serve_ends_with_exit_2() -> None:
    """``train.env_id:=FetchPush-v9`` is refused at start-up: the learner trains only sims of train.env_id, so it
    would otherwise run and ignore every sim."""
    line = _one_error_line(["pher_learner_node.learner.node", "--ros-args", "-p", "train.env_id:=FetchPush-v9"],
                           "pher_learner_node")  # fmt: skip
    assert "train.env_id: env_id 'FetchPush-v9' is not a supported goal environment" in line
