"""scripts/claims_table.py: the metrics on a small grid of known curves, and the README holds today's table."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))

from claims_table import beta_schedule, cell, last_tenth, steps_to_threshold  # noqa: E402
from claims_table import main as claims_main  # noqa: E402

from pher_learner_node.experiments.report import load_runs  # noqa: E402


def write_run(grid: Path, mode: str, seed: int, success: list[float], beta0: float = 0.4) -> None:
    """A run of 1,000 env steps and 100 updates per epoch, with this test success per epoch."""
    folder = grid / "runs" / mode / f"seed{seed}"
    folder.mkdir(parents=True)
    rows = ["epoch,env_steps,updates,test_success,wall_s"]
    rows += [f"{e},{1000 * e},{100 * e},{s},{10.0 * e}" for e, s in enumerate(success, start=1)]
    (folder / "progress.csv").write_text("\n".join(rows) + "\n")
    (folder / "config.yaml").write_text(f"replay:\n  beta0: {beta0}\n  beta_annealing_updates: 500\n")


def test_steps_to_the_threshold_and_the_last_tenth_of_epochs(tmp_path: Path) -> None:
    ten = [0.0] * 10
    write_run(tmp_path, "pher", 0, [*ten[:2], 0.9, *[1.0] * 17])  # 0.9 at epoch 3; last 2 epochs 1.0
    write_run(tmp_path, "pher", 1, [*ten[:4], 0.95, *[0.5] * 15])  # 0.9 at epoch 5; last 2 epochs 0.5
    write_run(tmp_path, "pher", 2, [0.8] * 20)  # never; last 2 epochs 0.8
    curves = load_runs(tmp_path)
    assert steps_to_threshold(curves) == "5k (2/3)"  # median of 3k, 5k and never
    assert last_tenth(curves) == "0.80 [0.65, 0.90]"  # window ceil(20/10) = 2 epochs
    assert cell(curves) == "5k (2/3); 0.80 [0.65, 0.90]"
    assert cell([]) == "not run"
    assert beta_schedule(tmp_path) == "0.4 → 1 by 5k"  # 500 updates at epoch 5


def test_a_median_seed_that_never_reaches_it_reads_never(tmp_path: Path) -> None:
    write_run(tmp_path, "uniform", 0, [0.9, 0.9])
    write_run(tmp_path, "uniform", 1, [0.0, 0.0])
    assert steps_to_threshold(load_runs(tmp_path)) == "— (1/2)"  # median of 1k and never


def test_a_missing_grid_is_one_error_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert claims_main(["--results-root", str(tmp_path)]) == 2
    assert capsys.readouterr().err.startswith("claims_table: no ")


def test_the_readme_holds_the_table_the_committed_csvs_give() -> None:
    printed = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "claims_table.py")], capture_output=True, text=True, check=True
    ).stdout.strip()
    assert printed in (ROOT / "README.md").read_text(encoding="utf-8"), (
        "README.md's claims table differs from `python scripts/claims_table.py`; paste its output"
    )
