"""scripts/compare.py end to end with real train_local processes on FetchReach (tiny config):
an interrupted grid resumes where it stopped and gives the same CSV as an uninterrupted run,
finished runs are skipped, the results folder's grid.yaml lists what was exported, and --plot-only
regenerates the figure and table from the CSVs."""

from __future__ import annotations

import csv
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from tests.harness.processes import alive
from tests.harness.waiting import wait_for

ROOT = Path(__file__).resolve().parents[2]
COMPARE = ROOT / "scripts" / "compare.py"
TINY = ["--cycles", "5", "--episodes-per-cycle", "1", "--num-envs", "1", "--updates-per-cycle", "2",
        "--batch-size", "32", "--network.hidden_size", "16", "--test-episodes", "2", "--torch-threads", "1"]  # fmt: skip
# columns that must match bit for bit between a resumed and an uninterrupted run (not wall_s)
DETERMINISTIC = ("epoch", "env_steps", "updates", "episodes", "test_success", "train_success", "mean_q",
                 "mean_abs_td", "critic_loss", "actor_loss", "buffer_transitions")  # fmt: skip


def compare_command(grid: Path, results: Path, epochs: int, seeds: tuple[int, ...] = (0,)) -> list[str]:
    return [sys.executable, str(COMPARE), "--env", "FetchReach-v4", "--modes", "pher", "--seeds",
            *map(str, seeds), "--epochs", str(epochs), "--grid-dir", str(grid), "--results-dir", str(results),
            "--", *TINY]  # fmt: skip


def rows(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def children(pid: int) -> list[int]:
    task = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(p) for p in task.read_text().split()] if task.exists() else []


@pytest.mark.timeout(300)
def test_interrupted_grid_resumes_bit_for_bit_and_plot_only_regenerates(tmp_path: Path) -> None:
    """An interrupted grid resumes bit for bit, a finished run is skipped, and --plot-only regenerates the figure
    and table. The results folder's grid.yaml is written from what compare.py exported, not copied from the grid
    folder's, which is the union of every command run in the folder (the Slide 1M grid shares its folder
    with the five-mode ablation) and would name modes and a budget the results do not hold, failing the
    committed-results check (the uninterrupted reference run's grid folder holds such a union)."""
    grid, results = tmp_path / "grid", tmp_path / "results"
    progress = grid / "pher" / "seed0" / "progress.csv"
    epochs = 3
    process = subprocess.Popen(compare_command(grid, results, epochs), cwd=ROOT, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)  # fmt: skip
    trainers: list[int] = []

    def first_epoch_or_exit() -> bool:
        nonlocal trainers
        trainers = children(process.pid) or trainers  # the trainers while they run, to check they end
        return len(rows(progress)) >= 1 or process.poll() is not None

    wait_for(first_epoch_or_exit, 180.0, "seed 0's first epoch")
    trainers = children(process.pid) or trainers
    finished_at_interrupt = len(rows(progress))
    process.send_signal(signal.SIGTERM)
    output, _ = process.communicate(timeout=60)
    assert 1 <= finished_at_interrupt < epochs, output
    assert process.returncode == 130, output
    assert "rerun the same command" in output
    assert trainers and not any(alive(pid) for pid in trainers), "compare.py left its train_local child running"
    interrupted_rows = len(rows(progress))
    assert interrupted_rows < epochs

    resumed = subprocess.run(compare_command(grid, results, epochs), cwd=ROOT, capture_output=True, text=True,
                             timeout=180)  # fmt: skip
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    assert "[resume] pher seed 0" in resumed.stdout
    assert "--resume" in (grid / "pher" / "seed0" / "train.log").read_text()
    again = subprocess.run(compare_command(grid, results, epochs), cwd=ROOT, capture_output=True, text=True,
                           timeout=180)  # fmt: skip
    assert again.returncode == 0 and "[done]   pher seed 0: 3 epochs" in again.stdout

    # the reference grid folder already holds another command's grid.yaml (more modes, seeds and epochs)
    reference, reference_results = tmp_path / "reference", tmp_path / "reference_results"
    reference.mkdir()
    earlier = {"env_id": "FetchReach-v4", "modes": ["uniform", "pher"], "seeds": [0, 1], "epochs": 5,
               "extra_args": TINY}  # fmt: skip
    (reference / "grid.yaml").write_text(yaml.safe_dump(earlier, sort_keys=False))
    straight = subprocess.run(compare_command(reference, reference_results, epochs), cwd=ROOT,
                              capture_output=True, text=True, timeout=180)  # fmt: skip
    assert straight.returncode == 0, straight.stderr
    got, want = rows(progress), rows(reference / "pher" / "seed0" / "progress.csv")
    assert [row["epoch"] for row in got] == ["1", "2", "3"]
    assert [{k: r[k] for k in DETERMINISTIC} for r in got] == [{k: r[k] for k in DETERMINISTIC} for r in want]
    # the results folder's grid.yaml lists what this command exported; the grid folder's is the union
    exported = yaml.safe_load((reference_results / "grid.yaml").read_text())
    assert (exported["modes"], exported["seeds"], exported["epochs"]) == (["pher"], [0], epochs)
    assert exported["extra_args"] == TINY and exported["env_id"] == "FetchReach-v4"
    union = yaml.safe_load((reference / "grid.yaml").read_text())
    assert (union["modes"], union["seeds"], union["epochs"]) == (["uniform", "pher"], [0, 1], 5)

    committed = results / "runs" / "pher" / "seed0" / "progress.csv"
    assert rows(committed) == got and (results / "runs" / "pher" / "seed0" / "config.yaml").is_file()
    table = (results / "table.md").read_text()
    png = results / "FetchReach-v4.png"
    png.unlink()
    (results / "table.md").unlink()
    plot_only = subprocess.run([sys.executable, str(COMPARE), "--env", "FetchReach-v4", "--results-dir",
                                str(results), "--plot-only"], cwd=ROOT, capture_output=True, text=True,
                               timeout=120)  # fmt: skip
    assert plot_only.returncode == 0, plot_only.stderr
    assert png.stat().st_size > 10_000
    assert (results / "table.md").read_text() == table
    assert "| pher | 1 | 3 | 750 |" in table


def test_plot_only_without_csvs_fails_clearly(tmp_path: Path) -> None:
    result = subprocess.run([sys.executable, str(COMPARE), "--env", "FetchReach-v4", "--results-dir",
                             str(tmp_path), "--plot-only"], cwd=ROOT, capture_output=True, text=True,
                            timeout=120)  # fmt: skip
    assert result.returncode == 2
    assert "nothing to plot" in result.stderr


def test_a_negative_progress_period_is_refused_before_anything_runs(tmp_path: Path) -> None:
    result = subprocess.run([sys.executable, str(COMPARE), "--env", "FetchReach-v4", "--epochs", "1",
                             "--grid-dir", str(tmp_path / "grid"), "--progress-every", "-5"], cwd=ROOT,
                            capture_output=True, text=True, timeout=120)  # fmt: skip
    assert result.returncode == 2
    assert "--progress-every must be >= 0 seconds, got -5.0" in result.stderr
    assert not (tmp_path / "grid").exists()
