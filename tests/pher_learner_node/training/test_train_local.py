"""The in-process trainer: run folder contents and bit-for-bit --resume."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
import torch

from pher_learner_node.checkpoint import load_checkpoint
from pher_learner_node.config import MatmulPrecision, UpdatePath
from pher_learner_node.run_folder import TRAIN_COLUMNS
from pher_learner_node.training.train_local import main

TINY = [
    "--env", "FetchReach-v4", "--replay", "pher_weighted", "--seed", "3", "--cycles", "2",
    "--episodes-per-cycle", "2", "--num-envs", "2", "--updates-per-cycle", "5", "--batch-size", "32",
    "--network.hidden_size", "16", "--network.hidden_layers", "2", "--test-episodes", "2",
    "--torch-threads", "1", "--replay.capacity_transitions", "20000", "--no-progress",
]  # fmt: skip
SHORT = [*TINY, "--cycles", "1", "--test-episodes", "1"]
"""TINY with epochs of one cycle (2 episodes, 5 updates) and one test episode, for runs that only compare a
resumed run with a straight one: the resume is at an epoch boundary whatever the epoch's length."""


def rows(run: Path) -> list[dict[str, str]]:
    with open(run / "progress.csv", newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.mark.parametrize(
    ("precision", "path"),
    [*((p, UpdatePath.AUTOGRAD) for p in MatmulPrecision), *((p, UpdatePath.FUSED) for p in MatmulPrecision)],
)
def test_resume_continues_bit_for_bit(tmp_path: Path, precision: MatmulPrecision, path: UpdatePath) -> None:
    """Within one ``ddpg.matmul_precision`` and ``ddpg.update_path`` a resumed run equals the
    straight one bit for bit (the fused path's cached target casts are rebuilt after the load).
    fp32 fused is the default on a CPU without native bf16, so it is covered like the others."""
    straight, resumed = tmp_path / "straight", tmp_path / "resumed"
    tiny = [*SHORT, "--ddpg.matmul_precision", precision.value, "--ddpg.update_path", path.value]
    assert main([*tiny, "--epochs", "2", "--out", str(straight)]) == 0
    assert main([*tiny, "--epochs", "1", "--out", str(resumed), "--no-plot"]) == 0
    assert len(rows(resumed)) == 1
    assert main([*SHORT, "--epochs", "2", "--out", str(resumed), "--resume"]) == 0
    recorded = load_checkpoint(resumed / "checkpoint.pt")["config"]
    assert (recorded["ddpg.matmul_precision"], recorded["ddpg.update_path"]) == (precision.value, path.value)
    a, b = rows(straight), rows(resumed)
    assert len(a) == len(b) == 2
    for row_a, row_b in zip(a, b, strict=True):
        assert {k: v for k, v in row_a.items() if k != "wall_s"} == {k: v for k, v in row_b.items() if k != "wall_s"}
    state_a = load_checkpoint(straight / "checkpoint.pt")["core"]["agent"]
    state_b = load_checkpoint(resumed / "checkpoint.pt")["core"]["agent"]
    for network in ("actor", "critic", "actor_target", "critic_target"):
        for name, tensor in state_a[network].items():
            assert torch.equal(tensor, state_b[network][name]), f"{network}.{name} differs after resume"
    assert tuple(a[0]) == TRAIN_COLUMNS
    assert (straight / "config.yaml").is_file()
    png = (straight / "success.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000


def test_pairs_mode_resumes_bit_for_bit(tmp_path: Path) -> None:
    """pher_weighted_pairs' pair tree (T(T+1)/2 leaves per episode) survives the checkpoint: a run
    stopped after one epoch and resumed writes the same CSV rows as an uninterrupted one."""
    pairs = [arg if arg != "pher_weighted" else "pher_weighted_pairs" for arg in TINY]
    straight, resumed = tmp_path / "straight", tmp_path / "resumed"
    assert main([*pairs, "--epochs", "2", "--out", str(straight), "--no-plot"]) == 0
    assert main([*pairs, "--epochs", "1", "--out", str(resumed), "--no-plot"]) == 0
    assert main([*pairs, "--epochs", "2", "--out", str(resumed), "--resume", "--no-plot"]) == 0
    for row_a, row_b in zip(rows(straight), rows(resumed), strict=True):
        assert {k: v for k, v in row_a.items() if k != "wall_s"} == {k: v for k, v in row_b.items() if k != "wall_s"}
    hindsight = load_checkpoint(resumed / "checkpoint.pt")["core"]["replay"]["hindsight"]
    assert hindsight["population"] == 8 * 50 * 51 // 2  # 2 epochs x 2 cycles x 2 episodes, T = 50


def test_params_file_under_the_command_line(tmp_path: Path) -> None:
    """--params-file: its /** values replace the defaults, the CLI replaces those, other nodes' entries
    are ignored; an unreadable file or a bad value is one line on stderr and exit 2."""
    from pher_learner_node.experiments.grid import train_local_config

    overlay = tmp_path / "overlay.yaml"
    overlay.write_text(
        "/**:\n  ros__parameters:\n    ddpg: {action_l2: 0.01, batch_size: 64}\n    train: {warmup_episodes: 4}\n"
        "pher_learner:\n  ros__parameters:\n    publish_period_s: 2.0\n"
    )
    config = train_local_config(["--params-file", str(overlay), "--batch-size", "32"])
    assert (config.ddpg.action_l2, config.ddpg.batch_size, config.train.warmup_episodes) == (0.01, 32, 4)
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    ddpg: {gamma: 1.5}\n")
    for path in (bad, tmp_path / "missing.yaml"):
        assert main(["--params-file", str(path), "--out", str(tmp_path / "run")]) == 2
    assert not (tmp_path / "run").exists()


def test_a_new_run_refuses_a_folder_with_a_checkpoint(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``train_local --out DIR`` without ``--resume`` on the folder of an earlier run exits 2 and leaves
    the folder as it was, rather than overwriting its checkpoint, CSV and config at the first epoch (e.g.
    a grid job launched by hand beside compare.py)."""
    run = tmp_path / "run"
    assert main([*TINY, "--epochs", "1", "--out", str(run), "--no-plot"]) == 0
    before = {path.name: path.read_bytes() for path in run.iterdir() if path.is_file()}
    capsys.readouterr()
    assert main([*TINY, "--epochs", "1", "--out", str(run), "--no-plot"]) == 2
    assert "holds the checkpoint of an earlier run: --resume continues it" in capsys.readouterr().err
    assert {path.name: path.read_bytes() for path in run.iterdir() if path.is_file()} == before


def test_bad_resume_or_bag_options_end_with_one_line_and_write_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--resume`` on a folder whose checkpoint is corrupted is one error line with exit code 2 (no
    CheckpointError traceback), and ``--offline-updates`` without ``--from-bag`` is refused with the
    ``train_local: error:`` prefix before config.yaml is written."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "checkpoint.pt").write_bytes(b"not a checkpoint")
    assert main([*TINY, "--out", str(run), "--resume"]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and error[0].startswith("train_local: error: --resume: checkpoint "), error
    assert "is corrupted or not a torch file" in error[0]
    fresh = tmp_path / "fresh"
    assert main([*TINY, "--out", str(fresh), "--offline-updates", "5"]) == 2
    assert capsys.readouterr().err.strip() == "train_local: error: --offline-updates needs --from-bag"
    assert sorted(path.name for path in run.iterdir()) == ["checkpoint.pt"] and not fresh.exists()


def test_overlapped_updates_resume_bit_for_bit_and_differ_from_the_sequential_loop(tmp_path: Path) -> None:
    """``train.overlap_updates``: deterministic (a resumed run equals the straight one bit for bit),
    and not the sequential loop under another name (the updates see one cycle less of data)."""
    overlap = [*TINY, "--test-episodes", "1", "--train.overlap_updates", "true", "--no-plot"]
    straight, resumed, sequential = tmp_path / "straight", tmp_path / "resumed", tmp_path / "sequential"
    assert main([*overlap, "--epochs", "2", "--out", str(straight)]) == 0
    assert main([*overlap, "--epochs", "1", "--out", str(resumed)]) == 0
    assert main([*overlap, "--epochs", "2", "--out", str(resumed), "--resume"]) == 0
    assert main([*TINY, "--test-episodes", "1", "--epochs", "2", "--out", str(sequential), "--no-plot"]) == 0
    assert load_checkpoint(resumed / "checkpoint.pt")["config"]["train.overlap_updates"] is True

    def deterministic(run: Path) -> list[dict[str, str]]:
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in rows(run)]

    assert deterministic(straight) == deterministic(resumed)
    assert len(deterministic(straight)) == 2
    a = load_checkpoint(straight / "checkpoint.pt")["core"]["agent"]["critic"]
    b = load_checkpoint(sequential / "checkpoint.pt")["core"]["agent"]["critic"]
    assert not all(torch.equal(a[name], b[name]) for name in a)
    # the same data was collected and the same number of updates ran
    for row_o, row_s in zip(rows(straight), rows(sequential), strict=True):
        assert (row_o["env_steps"], row_o["updates"], row_o["episodes"]) == (
            row_s["env_steps"], row_s["updates"], row_s["episodes"])  # fmt: skip


def test_env_processes_change_only_the_speed_and_may_change_on_resume(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``train.env_processes 2`` writes the same CSV rows and networks as the default 1 (training and
    test envs stepped in two processes), and ``--resume`` may switch it (a speed-only field) without
    the "keeps the run's config" warning."""
    straight, split, resumed = tmp_path / "straight", tmp_path / "split", tmp_path / "resumed"
    one_cycle = [*TINY, "--cycles", "1"]  # both test episodes kept: the test envs are split over the processes too
    assert main([*one_cycle, "--epochs", "2", "--out", str(straight), "--no-plot"]) == 0
    assert main([*one_cycle, "--epochs", "2", "--out", str(split), "--no-plot", "--train.env_processes", "2"]) == 0
    assert main([*one_cycle, "--epochs", "1", "--out", str(resumed), "--no-plot", "--train.env_processes", "2"]) == 0
    capsys.readouterr()
    resume = ["--no-plot", "--resume", "--train.env_processes", "1"]
    assert main([*one_cycle, "--epochs", "2", "--out", str(resumed), *resume]) == 0
    assert "ignoring" not in capsys.readouterr().err
    assert load_checkpoint(resumed / "checkpoint.pt")["config"]["train.env_processes"] == 1
    assert load_checkpoint(split / "checkpoint.pt")["config"]["train.env_processes"] == 2

    def deterministic(run: Path) -> list[dict[str, str]]:
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in rows(run)]

    assert len(deterministic(straight)) == 2
    assert deterministic(straight) == deterministic(split) == deterministic(resumed)
    a = load_checkpoint(straight / "checkpoint.pt")["core"]["agent"]["critic"]
    b = load_checkpoint(split / "checkpoint.pt")["core"]["agent"]["critic"]
    assert all(torch.equal(a[name], b[name]) for name in a)


def test_an_env_failure_costs_its_episode_and_the_run_goes_on(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The first training env fails on its 5th step: the run finishes, with one episode (50 env steps) fewer
    stored than the same run without the fault, and says which env failed and why. Before, it ended the run."""
    from pher_learner_node.training import rollout
    from tests.pher_sim_node.faults import Fault, FaultyEnv

    assert main([*TINY, "--epochs", "1", "--out", str(tmp_path / "clean"), "--no-plot"]) == 0
    real, made = rollout.make_env, [0]

    def first_env_fails(env_id: str, **kwargs: object) -> object:
        made[0] += 1
        env = real(env_id, **kwargs)
        return FaultyEnv(env, 5, Fault.RAISE_AFTER) if made[0] == 1 else env

    monkeypatch.setattr(rollout, "make_env", first_env_fails)
    capsys.readouterr()
    assert main([*TINY, "--epochs", "1", "--out", str(tmp_path / "faulty"), "--no-plot"]) == 0
    err = capsys.readouterr().err
    assert (
        "train_local: training env (seed" in err and "failed on a step, its episode left out: InjectedFaultError" in err
    )
    assert "train_local: 1 episode(s) lost to env failures in this run" in err
    clean, faulty = rows(tmp_path / "clean")[-1], rows(tmp_path / "faulty")[-1]
    assert int(faulty["episodes"]) == int(clean["episodes"]) - 1
    assert int(faulty["env_steps"]) == int(clean["env_steps"]) - 50
    # the count survives a resume: it is in the checkpoint, not only in the process
    assert load_checkpoint(tmp_path / "faulty" / "checkpoint.pt")["trainer"]["env_failures"] == 1
    monkeypatch.setattr(rollout, "make_env", real)
    assert main([*TINY, "--epochs", "2", "--out", str(tmp_path / "faulty"), "--no-plot", "--resume"]) == 0
    assert "train_local: 1 episode(s) lost to env failures in this run" in capsys.readouterr().err


@pytest.mark.parametrize(
    "options",
    [
        ["--network.layer_norm", "true", "--ddpg.update_path", "fused", "--ddpg.matmul_precision", "fp32"],
        ["--network.layer_norm", "true", "--ddpg.update_path", "autograd", "--ddpg.matmul_precision", "fp32"],
        ["--replay.relabel", "future_actual", "--replay.future_fraction", "0.3", "--replay.actual_fraction", "0.5"],
        ["--replay.relabel", "future_actual", "--replay", "pher", "--network.layer_norm", "true"],
    ],
    ids=["layer_norm-fused", "layer_norm-autograd", "future_actual-pher_weighted", "future_actual-pher-layer_norm"],
)
def test_the_replay_and_network_options_resume_bit_for_bit(tmp_path: Path, options: list[str]) -> None:
    """A run with ``network.layer_norm`` or ``replay.relabel future_actual`` stopped after one epoch and
    resumed (without repeating the options: the checkpoint's config is the run's) writes the same CSV
    rows and ends with the same parameters, the LayerNorms' included, as an uninterrupted one."""
    straight, resumed = tmp_path / "straight", tmp_path / "resumed"
    assert main([*SHORT, *options, "--epochs", "2", "--out", str(straight), "--no-plot"]) == 0
    assert main([*SHORT, *options, "--epochs", "1", "--out", str(resumed), "--no-plot"]) == 0
    assert main([*SHORT, "--epochs", "2", "--out", str(resumed), "--resume", "--no-plot"]) == 0
    for row_a, row_b in zip(rows(straight), rows(resumed), strict=True):
        assert {k: v for k, v in row_a.items() if k != "wall_s"} == {k: v for k, v in row_b.items() if k != "wall_s"}
    state_a = load_checkpoint(straight / "checkpoint.pt")["core"]["agent"]
    state_b = load_checkpoint(resumed / "checkpoint.pt")["core"]["agent"]
    if "--network.layer_norm" in options:
        assert "net.1.weight" in state_a["critic"] and "net.1.bias" in state_a["actor_target"]
    recorded = load_checkpoint(resumed / "checkpoint.pt")["config"]
    given = dict(zip(options[::2], options[1::2], strict=True))
    assert recorded["replay.relabel"] == given.get("--replay.relabel", "future")
    assert recorded["network.layer_norm"] is ("--network.layer_norm" in given)
    for network in ("actor", "critic", "actor_target", "critic_target"):
        assert state_a[network].keys() == state_b[network].keys()
        for name, tensor in state_a[network].items():
            assert torch.equal(tensor, state_b[network][name]), f"{network}.{name} differs after resume"
