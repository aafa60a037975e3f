"""The node life cycle (``pher_msgs_py.node_lifecycle.run_node``) of the learner, policy and sim nodes: the exit
code of each ending, and the order of the teardown. Each case runs in its own process, since the teardown
watchdog it arms would end the test process."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CASE = """
import sys
from pher_msgs_py.node_lifecycle import run_node

def make():
    if {make_fails!r}:
        raise ValueError("bad parameter x")
    print("made")
    return "node"

def run(node):
    print("run", node)
    raise_it = {run_raises}
    if raise_it is not None:
        raise raise_it("stop")
    return 7

code = run_node("prog", make, run, config_errors=(ValueError,), finish=lambda n: print("finish", n),
                destroy=lambda n: print("destroy", n), shutdown=lambda: print("shutdown"))
print("code", code)
sys.exit(0)
"""


def lifecycle(make_fails: bool = False, run_raises: str = "") -> subprocess.CompletedProcess[str]:
    source = textwrap.dedent(CASE.format(make_fails=make_fails, run_raises=run_raises or None))
    return subprocess.run([sys.executable, "-c", source], cwd=ROOT, capture_output=True, text=True, timeout=60)


def test_a_run_returns_its_code_after_the_teardown_in_order() -> None:
    result = lifecycle()
    assert result.stdout.split("\n")[:-1] == ["made", "run node", "finish node", "destroy node", "shutdown", "code 7"]


def test_a_config_error_prints_one_line_and_is_code_2() -> None:
    result = lifecycle(make_fails=True)
    assert result.stdout.split("\n")[:-1] == ["shutdown", "code 2"]
    assert result.stderr == "prog: error: bad parameter x\n"


@pytest.mark.parametrize(
    "interrupt", ["KeyboardInterrupt", "__import__('rclpy.executors').executors.ExternalShutdownException"]
)
def test_an_interrupt_is_code_0(interrupt: str) -> None:
    result = lifecycle(run_raises=interrupt)
    assert result.stdout.split("\n")[:-1] == ["made", "run node", "finish node", "destroy node", "shutdown", "code 0"]


def test_an_unexpected_error_escapes_after_the_teardown() -> None:
    result = lifecycle(run_raises="RuntimeError")
    assert result.returncode == 1 and "RuntimeError: stop" in result.stderr
    assert result.stdout.split("\n")[:-1] == ["made", "run node", "finish node", "destroy node", "shutdown"]
