"""plot_success from CSV files and Curve objects."""

from __future__ import annotations

from pathlib import Path

import pytest

from pher_learner_node.plotting import Curve, plot_success, read_curve


def test_plot_from_csv_and_curves(tmp_path: Path) -> None:
    run = tmp_path / "run_a"
    run.mkdir()
    (run / "progress.csv").write_text("epoch,env_steps,test_success\n1,5000,0.1\n2,10000,0.6\n")
    curve = read_curve(run / "progress.csv")
    assert curve.label == "run_a" and curve.test_success == [0.1, 0.6]
    out = plot_success([run / "progress.csv", Curve("b", [1, 2], [4000, 8000], [0.2, 0.9])], tmp_path / "p.png", "t")
    assert out.read_bytes()[:4] == b"\x89PNG"


def test_missing_column_is_reported(tmp_path: Path) -> None:
    path = tmp_path / "bad.csv"
    path.write_text("epoch,success\n1,0.5\n")
    with pytest.raises(ValueError, match="lacks columns"):
        read_curve(path)
