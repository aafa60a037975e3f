"""scripts/config_search.py end to end with real train_local processes on FetchReach: each run
stops soon after its test success first reaches the target, a rerun trains nothing, and
--plot-only regenerates the same table from the exported CSVs."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SEARCH = ROOT / "scripts" / "config_search.py"
# FetchReach epochs of 1000 env steps; this config reaches test success 1.0 by epoch 2 on seed 0
COMMON = ["--cycles", "5", "--test-episodes", "4", "--torch-threads", "1"]


def successes(path: Path) -> list[float]:
    with open(path, newline="") as handle:
        return [float(row["test_success"]) for row in csv.DictReader(handle)]


@pytest.mark.timeout(300)
def test_search_stops_runs_at_the_target_resumes_and_regenerates(tmp_path: Path) -> None:
    search_dir, results = tmp_path / "search", tmp_path / "results"
    command = [sys.executable, str(SEARCH), "--env", "FetchReach-v4", "--seeds", "0", "--target", "0.5",
               "--max-env-steps", "6000", "--candidate", "batch128=--batch-size 128", "--candidate",
               "batch64=--batch-size 64", "--search-dir", str(search_dir), "--results-dir", str(results),
               "--jobs", "2", "--", *COMMON]  # fmt: skip
    first = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert first.returncode == 0, first.stdout + first.stderr
    for name in ("batch128", "batch64"):
        values = successes(search_dir / name / "seed0" / "progress.csv")
        crossing = next((i for i, value in enumerate(values) if value >= 0.5), None)
        if crossing is None:
            assert len(values) == 6, f"{name} neither reached 0.5 nor ran to its 6-epoch cap: {values}"
        else:
            # the stop rule is checked once a second; a FetchReach epoch takes a few seconds
            assert len(values) <= crossing + 2, f"{name} was not stopped at its target: {values}"
        assert successes(results / "runs" / name / "seed0" / "progress.csv") == values
    assert any(v >= 0.5 for v in successes(search_dir / "batch128" / "seed0" / "progress.csv"))
    assert "fewest env steps to 0.5:" in first.stdout

    again = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr
    assert "[run]" not in again.stdout and again.stdout.count("[done]") == 2

    table = (results / "table.md").read_text()
    (results / "table.md").unlink()
    (results / "search.png").unlink()
    plot_only = subprocess.run([sys.executable, str(SEARCH), "--env", "FetchReach-v4", "--results-dir",
                                str(results), "--plot-only"], cwd=ROOT, capture_output=True, text=True,
                               timeout=120)  # fmt: skip
    assert plot_only.returncode == 0, plot_only.stderr
    assert (results / "table.md").read_text() == table
    assert (results / "search.png").stat().st_size > 10_000
    assert "| batch128 | `--batch-size 128` | 1/1 |" in table


def test_a_changed_candidate_is_refused(tmp_path: Path) -> None:
    base = [sys.executable, str(SEARCH), "--env", "FetchReach-v4", "--max-env-steps", "1000", "--search-dir",
            str(tmp_path), "--results-dir", str(tmp_path / "results")]  # fmt: skip
    (tmp_path / "search.yaml").write_text(
        "env_id: FetchReach-v4\nmode: pher\ntarget: 0.9\nmax_epochs: 1\nseeds: [0]\ncommon_args: []\n"
        "candidates:\n  a: ['--batch-size', '64']\n"
    )
    result = subprocess.run([*base, "--candidate", "a=--batch-size 32"], cwd=ROOT, capture_output=True, text=True,
                            timeout=120)  # fmt: skip
    assert result.returncode == 2
    assert "candidate 'a' was recorded" in result.stderr
