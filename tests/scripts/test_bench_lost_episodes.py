"""scripts/bench_lost_episodes.py: bad options are refused before any stack starts (the measurement itself runs a
whole stack and is a script that prints figures, not a test)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))

from bench_lost_episodes import main as bench_main  # noqa: E402


@pytest.mark.parametrize(("argv", "message"), [(["--runs", "0"], "must be >= 1"),
                                               (["--baseline-root", "/nonexistent"], "has no scripts/run_stack.py")])  # fmt: skip
def test_bad_options_are_refused(argv: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        bench_main(argv)
    assert exit_info.value.code == 2 and message in capsys.readouterr().err
