"""scripts/bench_batched_lockstep.py runs its three DDS processes end to end (a check of the script, not a timing)."""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.dds
@pytest.mark.timeout(240)
def test_a_tiny_run_prints_a_finite_row_per_batch_size() -> None:
    command = [sys.executable, str(ROOT / "scripts" / "bench_batched_lockstep.py"), "--env-id", "FetchReach-v4",
               "--envs", "1", "3", "--rounds", "30", "--warmup", "5", "--timeout-s", "180"]  # fmt: skip
    result = subprocess.run(command, capture_output=True, text=True, timeout=220, check=False)
    assert result.returncode == 0, result.stderr[-2000:]
    rows = re.findall(r"^\s+(\d+)" + r"\s+(\S+)" * 5 + "$", result.stdout, re.MULTILINE)
    assert [int(row[0]) for row in rows] == [1, 3], result.stdout
    for row in rows:
        sim, physics, policy, total, rate = (float(v) for v in row[1:])
        assert all(math.isfinite(v) for v in (sim, physics, policy, total, rate)), result.stdout
        assert physics > 0 and policy > 0 and rate > 0 and total == pytest.approx(sim + policy, abs=2e-3)
