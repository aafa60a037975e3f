"""node_support: a learner or policy node given a bad parameter ends with one line and exit code 2.

Regression: a parameter out of range (ConfigError) or of the wrong type for rclpy (ParameterException) ended the
learner node, and a wrong-typed one the policy node, with a traceback and exit code 1, which a supervisor
respawns (three times, failing the same way) instead of reporting a config error.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

NODES = {"learner": ("pher_learner_node.learner.node", "pher_learner_node"),
         "policy": ("pher_learner_node.policy.node", "pher_policy_node")}  # fmt: skip
OUT_OF_RANGE = ("replay.alpha:=-3.0", "replay.alpha: must be a finite number in [0.0, 10.0], got -3.0")
WRONG_TYPE = ("network.hidden_size:=1.5", "Trying to set parameter 'network.hidden_size' to '1.5'")
CASES = [("learner", *OUT_OF_RANGE), ("learner", *WRONG_TYPE),
         ("learner", "checkpoint_period_s:=soon", "Trying to set parameter 'checkpoint_period_s' to 'soon'"),
         ("policy", *OUT_OF_RANGE), ("policy", *WRONG_TYPE),
         ("policy", "wait_for_learner:=maybe", "Trying to set parameter 'wait_for_learner' to 'maybe'")]  # fmt: skip


@pytest.mark.parametrize(("node", "parameter", "message"), CASES, ids=[f"{n}-{p.split(':=')[0]}" for n, p, _ in CASES])
def test_a_bad_parameter_ends_the_node_with_exit_2_and_one_line(node: str, parameter: str, message: str) -> None:
    module, name = NODES[node]
    result = subprocess.run([sys.executable, "-m", module, "--ros-args", "-p", parameter],
                            capture_output=True, text=True, timeout=60)  # fmt: skip
    assert result.returncode == 2, result.stderr[-2000:]
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{name}: error: ") and message in lines[0], lines
