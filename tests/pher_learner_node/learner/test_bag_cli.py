"""The installed pher-bag's ``episodes`` verb (the learner's assembler) on real bag files, no DDS."""

from __future__ import annotations

from pathlib import Path

from tests.pher_msgs_py.tools.test_bag_cli import record_two_sims, run_bag


def test_episodes_validates_through_the_assembler(tmp_path: Path) -> None:
    record_two_sims(tmp_path / "bag")
    result = run_bag("episodes", str(tmp_path / "bag"))
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0] == "sim_a: 2 episodes"
    assert lines[1].startswith("  episode      0: steps    5  return    -5.0000  success True")
    assert "sim_b: 1 episodes" in lines
    assert lines[-1].startswith("stored 3 episodes from 23 step records; dropped incomplete 0, out_of_order 1,")
