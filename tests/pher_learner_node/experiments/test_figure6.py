"""figure6: trailing means, the β schedule read from the runs, panels from real results folders,
and the PNG (matplotlib, real files)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pher_learner_node.experiments.aggregate import ResultsError, RunCurve
from pher_learner_node.experiments.figure6 import beta_schedule, plot_figure6, smoothed, task_panel

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def write_run(results: Path, mode: str, seed: int, success: list[float], beta0: float = 0.0) -> None:
    folder = results / "runs" / mode / f"seed{seed}"
    folder.mkdir(parents=True)
    rows = [f"{e},{e * 5000},{e * 500},{0.1 * e},{s}" for e, s in enumerate(success, start=1)]
    (folder / "progress.csv").write_text("epoch,env_steps,updates,wall_s,test_success\n" + "\n".join(rows) + "\n")
    (folder / "config.yaml").write_text(f"replay:\n  mode: {mode}\n  beta0: {beta0}\n")


def test_smoothed_is_the_trailing_window_mean_by_hand() -> None:
    epochs = np.arange(1.0, 5.0)
    curve = RunCurve("pher", 0, epochs, epochs * 1000, np.array([0.0, 0.2, 0.4, 1.0]))
    np.testing.assert_allclose(smoothed(curve, 2).test_success, [0.0, 0.1, 0.3, 0.7])
    np.testing.assert_allclose(smoothed(curve, 3).test_success, [0.0, 0.1, 0.2, 1.6 / 3])
    np.testing.assert_allclose(smoothed(curve, 1).test_success, curve.test_success)
    with pytest.raises(ResultsError, match="window must be >= 1"):
        smoothed(curve, 0)


def test_beta_schedule_names_the_paper_or_schaul_and_refuses_mixed_grids(tmp_path: Path) -> None:
    write_run(tmp_path / "paper", "pher", 0, [0.1], beta0=0.0)
    write_run(tmp_path / "schaul", "pher", 0, [0.1], beta0=0.4)
    write_run(tmp_path / "mixed", "pher", 0, [0.1], beta0=0.0)
    write_run(tmp_path / "mixed", "uniform", 0, [0.1], beta0=0.4)
    run = RunCurve("pher", 0, np.ones(1), np.ones(1), np.zeros(1))
    assert beta_schedule(tmp_path / "paper", [run]) == "β0 = 0 → 1 (paper)"
    assert beta_schedule(tmp_path / "schaul", [run]) == "β0 = 0.4 → 1 (Schaul)"
    other = RunCurve("uniform", 0, np.ones(1), np.ones(1), np.zeros(1))
    with pytest.raises(ResultsError, match=r"differ in replay.beta0 \[0.0, 0.4\]"):
        beta_schedule(tmp_path / "mixed", [run, other])
    with pytest.raises(ResultsError, match=r"seed7/config\.yaml: cannot read replay\.beta0"):
        beta_schedule(tmp_path / "paper", [RunCurve("pher", 7, np.ones(1), np.ones(1), np.zeros(1))])


def test_a_panel_cuts_every_run_to_the_shortest_and_orders_the_modes(tmp_path: Path) -> None:
    write_run(tmp_path, "uniform", 0, [0.0, 0.2, 0.4])
    write_run(tmp_path, "uniform", 1, [0.0, 0.4, 0.8, 1.0])  # one epoch more: cut
    write_run(tmp_path, "pher_weighted_per_tree", 0, [0.1, 0.1, 0.1])
    write_run(tmp_path, "pher", 0, [0.2, 0.2, 0.2])
    panel = task_panel(tmp_path, window=2, task="Task-v0")
    assert [b.mode for b in panel.bands] == ["uniform", "pher", "pher_weighted_per_tree"]
    uniform = panel.bands[0]
    # trailing 2-epoch means: seed 0 [0, 0.1, 0.3], seed 1 [0, 0.2, 0.6]; median of two = their mean
    np.testing.assert_allclose(uniform.median, [0.0, 0.15, 0.45])
    np.testing.assert_allclose(uniform.env_steps, [5000, 10000, 15000])
    assert (panel.env_steps, panel.seeds) == (15000.0, 1)
    assert panel.title == "Task-v0: 15k env steps, 1 seed, β0 = 0 → 1 (paper)"


def test_the_figure_is_a_png_with_one_panel_per_task(tmp_path: Path) -> None:
    for task in ("A", "B", "C"):
        write_run(tmp_path / task, "uniform", 0, [0.0, 0.5])
        write_run(tmp_path / task, "pher", 0, [0.5, 1.0])
    panels = [task_panel(tmp_path / task, window=1) for task in ("A", "B", "C")]
    out = plot_figure6(panels, tmp_path / "figures" / "figure6.png", window=1, title="t")
    assert out.read_bytes().startswith(PNG_SIGNATURE)
    with pytest.raises(ResultsError, match="no task"):
        plot_figure6([], tmp_path / "none.png", window=1)
