"""scripts/plot_precision_check.py: per seed, env steps to 0.9 by the window's end, the late mean over the window asked for and the
last epoch, from the CSVs of a reference and candidate folders; a bad window or a missing folder is an error."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))

from plot_precision_check import main as check_main  # noqa: E402

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def write_run(folder: Path, seed: int, success: list[float]) -> None:
    run = folder / "runs" / "pher" / f"seed{seed}"
    run.mkdir(parents=True)
    rows = ["epoch,env_steps,test_success,wall_s"]
    rows += [f"{epoch},{epoch * 5000},{value},{epoch * 30.0}" for epoch, value in enumerate(success, start=1)]
    (run / "progress.csv").write_text("\n".join(rows) + "\n")


def test_the_table_reads_each_seed_over_the_given_window(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    reference, candidate = tmp_path / "reference", tmp_path / "candidate"
    write_run(reference, 0, [0.0, 0.5, 0.9, 1.0])
    write_run(reference, 1, [0.0, 0.1, 0.2, 0.3])
    write_run(candidate, 0, [0.9, 0.8, 0.7, 0.6])
    out_png = tmp_path / "check.png"
    argv = ["--reference", str(reference), "--reference-label", "in process", "--candidate", str(candidate),
            "--late-epochs", "3", "4", "--out", str(out_png)]  # fmt: skip
    assert check_main(argv) == 0
    out = capsys.readouterr().out
    assert "mean test success, epochs 3-4" in out
    assert "| in process | 15k, never | 0.95, 0.25 (0.60) | 1.0, 0.3 |" in out
    assert "| candidate | 5k | 0.65 (0.65) | 0.6 |" in out
    assert out_png.read_bytes().startswith(PNG_SIGNATURE)
    argv[argv.index("--late-epochs") + 1 : argv.index("--late-epochs") + 3] = ["2", "3"]  # a window before the end
    assert check_main(argv) == 0
    out = capsys.readouterr().out
    assert "| candidate | 5k | 0.75 (0.75) | 0.7 |" in out  # epoch 3, not the last (4)
    assert "| in process | 15k, never |" in out and "env steps to 0.9 by epoch 3" in out
    argv[argv.index("--late-epochs") + 1 : argv.index("--late-epochs") + 3] = ["1", "2"]
    assert check_main(argv) == 0
    # the 0.9 crossing is read up to the window's last epoch, so a longer reference run shows no crossing
    # after the budget its candidates stopped at (reference seed 0 crosses at epoch 3).
    assert "| in process | never, never |" in capsys.readouterr().out


def test_a_bad_window_or_a_missing_folder_is_an_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_run(tmp_path / "reference", 0, [0.5])
    with pytest.raises(SystemExit) as exit_info:
        check_main(["--reference", str(tmp_path / "reference"), "--late-epochs", "5", "2"])
    assert exit_info.value.code == 2 and "FIRST <= LAST" in capsys.readouterr().err
    missing = ["--reference", str(tmp_path / "reference"), "--candidate", str(tmp_path / "nothing")]
    assert check_main(missing) == 2
    assert "no pher runs under" in capsys.readouterr().err
