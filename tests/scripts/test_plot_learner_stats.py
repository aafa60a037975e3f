"""scripts/plot_learner_stats.py: the figure next to the results and the end points printed; a broken folder
is a clear error with exit code 2."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))

from plot_learner_stats import main as plot_main  # noqa: E402

from tests.pher_learner_node.experiments.test_learner_stats import PNG_SIGNATURE, write_stats  # noqa: E402


def test_the_script_writes_the_figure_and_prints_the_last_window(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    write_stats(tmp_path, "uniform", 0, [-1.0, -2.0, -3.0], [0.1, 0.2, 0.3])
    write_stats(tmp_path, "uniform", 1, [-3.0, -4.0, -5.0], [0.3, 0.4, 0.5])
    assert plot_main(["--results-dir", str(tmp_path), "--statistics", "mean_q", "mean_abs_td", "--window", "2"]) == 0
    out = capsys.readouterr().out
    assert "mean_q: last 2-epoch mean" in out
    assert "-3.5000 [-4.0000, -3.0000]  at 3,000 env steps, 2 seeds" in out  # the seeds: -2.5 and -4.5
    assert (tmp_path / "learner_stats.png").read_bytes().startswith(PNG_SIGNATURE)
    assert plot_main(["--results-dir", str(tmp_path / "missing")]) == 2
    assert "nothing to plot" in capsys.readouterr().err
    # a grid folder (runs still training) holds the <mode>/seed<k> folders itself
    assert plot_main(["--grid-dir", str(tmp_path / "runs"), "--statistics", "mean_q", "--window", "2"]) == 0
    assert "-3.5000 [-4.0000, -3.0000]" in capsys.readouterr().out
    assert (tmp_path / "runs" / "learner_stats.png").read_bytes().startswith(PNG_SIGNATURE)
