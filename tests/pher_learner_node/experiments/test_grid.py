"""The grid's bookkeeping: budget → epochs, run states from real files, commands, grid.yaml."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from pher_learner_node.experiments.grid import (
    GRID_FILE,
    Cell,
    GridError,
    GridSpec,
    RunState,
    cells,
    check_new_runs_share_the_config,
    check_or_write_grid_file,
    epochs_for_budget,
    run_grid,
    run_state,
    steps_per_epoch,
    train_command,
    train_local_config,
)
from pher_learner_node.params import flatten
from pher_learner_node.run_folder import nested


def test_epochs_for_budget_rounds_up_and_counts_warmup() -> None:
    assert epochs_for_budget(10_000, 1_000) == 10
    assert epochs_for_budget(10_001, 1_000) == 11
    assert epochs_for_budget(10_000, 1_000, warmup=500) == 10  # ceil(9500 / 1000)
    assert epochs_for_budget(10, 1_000) == 1
    with pytest.raises(GridError, match="per epoch"):
        epochs_for_budget(10, 0)


def test_steps_per_epoch_follows_the_train_local_config() -> None:
    """FetchReach has 50-step episodes: 10 cycles x 2 episodes = 1000 steps; warm-up 4 x 50."""
    extra = ["--cycles", "10", "--episodes-per-cycle", "2", "--num-envs", "2", "--train.warmup_episodes", "4"]
    assert steps_per_epoch("FetchReach-v4", extra) == (1000, 200)


def test_spec_refuses_arguments_that_the_grid_sets() -> None:
    for bad in (["--seed", "3"], ["--train.seed=3"], ["--replay", "per"], ["--out", "x"], ["--epochs", "2"]):
        with pytest.raises(GridError, match="may not set"):
            GridSpec("FetchReach-v4", ("pher",), (0,), 1, tuple(bad))
    with pytest.raises(GridError, match="distinct"):
        GridSpec("FetchReach-v4", ("pher", "pher"), (0,), 1)
    with pytest.raises(GridError, match="seeds"):
        GridSpec("FetchReach-v4", ("pher",), (), 1)


def test_cells_are_seed_major(tmp_path: Path) -> None:
    spec = GridSpec("FetchReach-v4", ("uniform", "pher"), (0, 1), 2)
    order = [(c.mode, c.seed) for c in cells(spec, tmp_path)]
    assert order == [("uniform", 0), ("pher", 0), ("uniform", 1), ("pher", 1)]
    assert cells(spec, tmp_path)[1].folder == tmp_path / "pher" / "seed0"


def write_progress(folder: Path, epochs: int) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    rows = "".join(f"{e},{e * 100},0.0\n" for e in range(1, epochs + 1))
    (folder / "progress.csv").write_text("epoch,env_steps,test_success\n" + rows)


def test_run_state_from_files(tmp_path: Path) -> None:
    cell = Cell("pher", 0, tmp_path / "pher" / "seed0")
    assert run_state(cell, 3) is RunState.NEW
    write_progress(cell.folder, 2)
    assert run_state(cell, 3) is RunState.NEW  # a CSV without checkpoint cannot be resumed
    (cell.folder / "checkpoint.pt").write_bytes(b"x")
    assert run_state(cell, 3) is RunState.RESUME
    assert run_state(cell, 2) is RunState.DONE


def test_train_command_resumes_only_when_asked(tmp_path: Path) -> None:
    spec = GridSpec("FetchReach-v4", ("pher",), (4,), 7, ("--batch-size", "64"))
    cell = cells(spec, tmp_path)[0]
    fresh = train_command(spec, cell, RunState.NEW)
    assert fresh[1:3] == ["-m", "pher_learner_node.training.train_local"]
    assert "--resume" not in fresh
    assert fresh[-2:] == ["--batch-size", "64"]
    joined = " ".join(fresh)
    assert "--replay pher --seed 4 --epochs 7" in joined and f"--out {cell.folder}" in joined
    assert "--resume" in train_command(spec, cell, RunState.RESUME)


def test_grid_file_refuses_other_arguments_and_merges_modes(tmp_path: Path) -> None:
    first = GridSpec("FetchReach-v4", ("pher",), (0,), 2, ("--batch-size", "64"))
    check_or_write_grid_file(first, tmp_path)
    check_or_write_grid_file(GridSpec("FetchReach-v4", ("uniform",), (1,), 5, ("--batch-size", "64")), tmp_path)
    text = (tmp_path / GRID_FILE).read_text()
    assert "- pher\n- uniform" in text and "epochs: 5" in text
    with pytest.raises(GridError, match="batch-size"):
        check_or_write_grid_file(GridSpec("FetchReach-v4", ("pher",), (0,), 2, ("--batch-size", "32")), tmp_path)
    with pytest.raises(GridError, match="FetchPush"):
        check_or_write_grid_file(GridSpec("FetchPush-v4", ("pher",), (0,), 2, ("--batch-size", "64")), tmp_path)


def write_run(folder: Path, arguments: list[str], **changed: object) -> None:
    """A run folder's config.yaml as train_local writes it, with ``changed`` fields."""
    flat = {**flatten(train_local_config(arguments)), **changed}
    folder.mkdir(parents=True)
    (folder / "config.yaml").write_text(yaml.safe_dump(nested(flat), sort_keys=False))


def test_new_runs_must_share_the_config_of_the_grid_s_runs(tmp_path: Path) -> None:
    """compare.py checks the resolved config of a grid's new runs, not only its arguments: a run added
    after a default changed (here ddpg.update_path autograd -> fused) is refused rather than joining a
    grid of runs trained with the old default."""
    spec = GridSpec("FetchReach-v4", ("pher", "uniform"), (0, 1), 1, ("--batch-size", "64"))
    arguments = ["--env", "FetchReach-v4", "--batch-size", "64"]
    # runs differ by mode, seed and epochs by design: accepted
    write_run(tmp_path / "pher" / "seed0", [*arguments, "--replay", "pher", "--seed", "0", "--epochs", "7"])
    check_new_runs_share_the_config(spec, tmp_path, [tmp_path / "uniform" / "seed1"])
    # and by the speed-only fields (the same numbers bit for bit): accepted
    write_run(tmp_path / "pher" / "seed2", arguments, **{"train.env_processes": 2})
    check_new_runs_share_the_config(spec, tmp_path, [tmp_path / "uniform" / "seed1"])
    write_run(tmp_path / "uniform" / "seed0", [*arguments, "--replay", "uniform"], **{"ddpg.update_path": "autograd"})
    with pytest.raises(GridError, match=r"ddpg\.update_path 'autograd' \(a new run: 'fused'\)"):
        check_new_runs_share_the_config(spec, tmp_path, [tmp_path / "pher" / "seed1"])
    check_new_runs_share_the_config(spec, tmp_path, [])  # only resumes: each keeps its own config
    # run_grid refuses before it starts anything (uniform seed 0 finished its 1 epoch; the rest are new)
    (tmp_path / "uniform" / "seed0" / "progress.csv").write_text("epoch,test_success\n1,0.5\n")
    with pytest.raises(GridError, match="update_path"):
        run_grid(spec, tmp_path, jobs=1, report=lambda _line: None)
    assert not (tmp_path / "pher" / "seed1").exists()


def test_a_config_that_predates_a_field_reads_as_the_runs_of_its_time(tmp_path: Path) -> None:
    """A config.yaml without ddpg.update_path was trained with autograd (RECORDED_BEFORE_FIELD)."""
    arguments = ["--env", "FetchReach-v4"]
    write_run(tmp_path / "pher" / "seed0", arguments)
    text = (tmp_path / "pher" / "seed0" / "config.yaml").read_text().replace("  update_path: fused\n", "")
    (tmp_path / "pher" / "seed0" / "config.yaml").write_text(text)
    spec = GridSpec("FetchReach-v4", ("pher",), (0, 1), 1, ())
    with pytest.raises(GridError, match="update_path 'autograd'"):
        check_new_runs_share_the_config(spec, tmp_path, [tmp_path / "pher" / "seed1"])
