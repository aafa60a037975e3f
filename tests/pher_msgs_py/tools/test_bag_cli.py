"""pher-bag info on real bag files (no DDS), through scripts/bag.py as a user runs it (``episodes``:
tests/pher_learner_node/learner/test_bag_cli.py)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from rclpy.serialization import serialize_message

from pher_msgs_py.bag import BagRecorderCore, SplitPolicy
from pher_msgs_py.bag.recorder import STEP_TYPE
from pher_msgs_py.ros_messages import to_msg
from tests.pher_msgs_py.bag.messages import spec, step_record

ROOT = Path(__file__).resolve().parents[3]


def run_bag(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "bag.py"), *args],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


def record_two_sims(directory: Path) -> None:
    """sim_a: episodes 0, 1 (5 steps, as the spec says); sim_b: episode 0, and episode 1 with step 2 missing."""
    core = BagRecorderCore(directory, SplitPolicy(max_episodes=2))
    core.write("/pher/sim_a/spec", "std_msgs/msg/String", serialize_message(to_msg(spec("sim_a"))), 1_000_000_000)
    t = 2_000_000_000
    for episode in range(2):
        for k in range(6):
            for sim in ("sim_a", "sim_b"):
                if (sim, episode, k) == ("sim_b", 1, 2):
                    continue
                core.write(
                    f"/pher/{sim}/step", STEP_TYPE, serialize_message(to_msg(step_record(episode, k, k == 5))), t
                )
                t += 250_000_000
    core.close()


def test_info_sums_every_split(tmp_path: Path) -> None:
    record_two_sims(tmp_path / "bag")
    result = run_bag("info", str(tmp_path / "bag"))
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert "Splits:            2 readable, 0 not" in out
    assert "Messages:          24\n" in out
    assert "Duration:          6.500000000s" in out  # spec at 1 s; 23 steps from 2 s, 0.25 s apart: last at 7.5 s
    assert "Topic: /pher/sim_a/step | Type: std_msgs/msg/Float64MultiArray | Count: 12 |" in out
    assert "Topic: /pher/sim_b/step | Type: std_msgs/msg/Float64MultiArray | Count: 11 |" in out
    assert "Topic: /pher/sim_a/spec | Type: std_msgs/msg/String | Count: 1 |" in out
    assert "  sim_a: 2\n  sim_b: 2\n" in out  # closing records; `episodes` validates them
    assert "  split_0000: closed" in out and "  split_0001: closed" in out


def test_not_a_bag_and_a_corrupt_split(tmp_path: Path) -> None:
    result = run_bag("info", str(tmp_path / "nothing"))
    assert (result.returncode, result.stdout) == (2, "")
    assert result.stderr == f"pher-bag: error: {tmp_path / 'nothing'}: not a bag: does not exist\n"
    record_two_sims(tmp_path / "bag")
    mcap = tmp_path / "bag" / "split_0000" / "split_0000.mcap"
    mcap.write_bytes(mcap.read_bytes()[:100])
    result = run_bag("info", str(tmp_path / "bag"))
    assert result.returncode == 1
    assert "Splits:            1 readable, 1 not" in result.stdout
    assert f"pher-bag: warning: split_0000: corrupt or truncated: {mcap}: truncated" in result.stderr
    assert "Traceback" not in result.stderr


def test_the_message_package_alone_has_no_episodes_verb(tmp_path: Path) -> None:
    """``python -m pher_msgs_py.tools.bag`` is the learner-free tool: ``episodes`` is refused as a usage error."""
    record_two_sims(tmp_path / "bag")
    result = subprocess.run(
        [sys.executable, "-m", "pher_msgs_py.tools.bag", "episodes", str(tmp_path / "bag")],
        capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert result.returncode == 2 and "invalid choice: 'episodes'" in result.stderr, result.stderr
