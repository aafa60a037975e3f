"""scripts/bench_ros_overhead.py works end to end with a tiny step count (a check of the script, not a timing)."""

from __future__ import annotations

import importlib.util
import math
import os
import re
import sys
import time
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]


def load_bench() -> Any:
    spec = importlib.util.spec_from_file_location("bench_ros_overhead", ROOT / "scripts" / "bench_ros_overhead.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench_ros_overhead"] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_process_cpu_counts_this_process_busy_time() -> None:
    bench = load_bench()
    before = bench.process_cpu_s(os.getpid())
    until = time.process_time() + 0.2
    while time.process_time() < until:
        pass
    assert 0.1 <= bench.process_cpu_s(os.getpid()) - before < 5.0


@pytest.mark.dds
@pytest.mark.timeout(150)
def test_a_tiny_run_prints_finite_per_step_figures(capsys: pytest.CaptureFixture[str]) -> None:
    bench = load_bench()
    assert bench.main(["--env-id", "FetchReach-v4", "--steps", "40", "--rounds", "1"]) == 0
    out = capsys.readouterr().out
    row = re.search(r"^this\s+(\S+)\s+(\S+)\s+(\S+)\s+(\S+)\s+(\S+)$", out, re.MULTILINE)
    assert row is not None, out
    sim, sim_over_raw, policy, total, rate = (float(v) for v in row.groups())
    assert all(math.isfinite(v) for v in (sim, sim_over_raw, policy, total, rate)), out
    assert sim > 0 and policy > 0 and rate > 0 and total == pytest.approx(sim_over_raw + policy, abs=2e-3), out
