"""Run the tools as real processes (the way a user does) and capture their output."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Sequence


def run_tool(module: str, args: Sequence[str], timeout: float = 30.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", module, *args], capture_output=True, text=True, timeout=timeout, check=False
    )


def topic(*args: str, timeout: float = 30.0) -> subprocess.CompletedProcess[str]:
    return run_tool("pher_msgs_py.tools.topic", args, timeout)


def bag(*args: str, timeout: float = 30.0) -> subprocess.CompletedProcess[str]:
    return run_tool("pher_learner_node.learner.bag_cli", args, timeout)  # the installed pher-bag
