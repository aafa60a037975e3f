"""scripts/plot_figure6.py: panels from results folders, a missing folder skipped, a broken one a clear error."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))

from plot_figure6 import drawn_folder  # noqa: E402
from plot_figure6 import main as plot_main  # noqa: E402

from tests.pher_learner_node.experiments.test_figure6 import PNG_SIGNATURE, write_run  # noqa: E402


def test_the_script_skips_a_missing_task_and_fails_clearly_on_a_broken_one(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    write_run(tmp_path / "A", "uniform", 0, [0.0, 0.5, 1.0])
    out = tmp_path / "figure6.png"
    assert plot_main(["--task", str(tmp_path / "A"), "--task", str(tmp_path / "missing"), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "missing: no runs folder, skipped" in captured.err
    assert "uniform" in captured.out and "0.50 [0.50, 0.50]" in captured.out  # last 10-epoch mean of 3 epochs
    assert out.read_bytes().startswith(PNG_SIGNATURE)
    (tmp_path / "A" / "runs" / "uniform" / "seed0" / "config.yaml").unlink()
    assert plot_main(["--task", str(tmp_path / "A"), "--out", str(out)]) == 2
    assert "cannot read replay.beta0" in capsys.readouterr().err


def test_a_default_task_is_drawn_from_its_interim_folder_while_that_exists(tmp_path: Path) -> None:
    """The default figure draws a task's interim grid (e.g. Hand's 900k) while that exists, not the smoke
    runs committed next to it."""
    write_run(tmp_path / "Hand", "uniform", 0, [0.0])
    assert drawn_folder(tmp_path / "Hand") == tmp_path / "Hand"
    (tmp_path / "Hand-interim").mkdir()  # an interim folder without runs is not drawn
    assert drawn_folder(tmp_path / "Hand") == tmp_path / "Hand"
    write_run(tmp_path / "Hand-interim", "uniform", 0, [0.0, 0.1])
    assert drawn_folder(tmp_path / "Hand") == tmp_path / "Hand-interim"
