"""Reading a grid at fixed budgets: window means, the per-seed lead counts, crossings, Q/TD stats."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pher_learner_node.experiments.aggregate import ResultsError, RunCurve
from pher_learner_node.experiments.milestones import (
    crossings_table,
    final_statistics,
    lead_table,
    milestone_table,
    window_mean,
)


def curve(mode: str, seed: int, success: list[float], steps_per_epoch: int = 1000) -> RunCurve:
    epochs = np.arange(1, len(success) + 1, dtype=np.float64)
    return RunCurve(mode, seed, epochs, epochs * steps_per_epoch, np.array(success, dtype=np.float64))


def test_window_mean_ends_at_the_first_epoch_that_reaches_the_budget() -> None:
    run = curve("pher", 0, [0.0, 0.1, 0.2, 0.3, 0.4, 0.5])
    assert window_mean(run, 3000, window=2) == pytest.approx(0.15)  # epochs 2-3
    assert window_mean(run, 2500, window=2) == pytest.approx(0.15)  # 2500 is first reached at epoch 3
    assert window_mean(run, 1000, window=5) == pytest.approx(0.0)  # fewer epochs than the window
    assert window_mean(run, 6000, window=1) == pytest.approx(0.5)
    with pytest.raises(ResultsError, match="ends at 6,000 env steps, before 7,000"):
        window_mean(run, 7000, window=1)
    with pytest.raises(ResultsError, match="window must be >= 1"):
        window_mean(run, 1000, window=0)


def test_tables_by_hand() -> None:
    curves = {
        "pher": [curve("pher", 0, [0.2, 0.4]), curve("pher", 1, [0.0, 0.6]), curve("pher", 2, [0.1, 0.9])],
        "uniform": [curve("uniform", 0, [0.2, 0.2]), curve("uniform", 1, [0.1, 0.6]), curve("uniform", 2, [0.0, 0.1])],
    }
    table = milestone_table(curves, [1000, 2000], window=1).splitlines()
    assert table[0] == "| mode | seeds | 1k | 2k |"
    assert table[2] == "| pher | 3 | 0.10 [0.05, 0.15] | 0.60 [0.50, 0.75] |"
    assert table[3] == "| uniform | 3 | 0.10 [0.05, 0.15] | 0.20 [0.15, 0.40] |"
    leads = lead_table(curves, [1000, 2000], window=1).splitlines()
    # epoch 1: seed 0 tied, seed 1 below, seed 2 above; epoch 2: above, tied, above
    assert leads[2] == "| pher vs uniform | 1/1/1 | 2/0/1 |"
    crossings = crossings_table(curves, [0.5]).splitlines()
    assert crossings[2] == "| pher | never, 2k, 2k |"
    assert crossings[3] == "| uniform | never, 2k, never |"


def test_final_statistics_average_the_last_rows(tmp_path: Path) -> None:
    path = tmp_path / "progress.csv"
    path.write_text("epoch,mean_q,mean_abs_td,critic_loss\n1,-1,0.5,0.1\n2,-2,0.3,0.2\n3,-4,0.1,0.3\n")
    assert final_statistics(path, window=2) == pytest.approx({"mean_q": -3.0, "mean_abs_td": 0.2, "critic_loss": 0.25})
    path.write_text("epoch,mean_q\n1,-1\n")
    with pytest.raises(ResultsError, match="lacks columns"):
        final_statistics(path, window=2)
