"""The in-process trainer: run folder contents and bit-for-bit --resume."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
import torch

from pher_learner_node.checkpoint import load_checkpoint
from pher_learner_node.config import MatmulPrecision
from pher_learner_node.train_local import CSV_COLUMNS, main

TINY = [
    "--env", "FetchReach-v4", "--replay", "pher_weighted", "--seed", "3", "--cycles", "2",
    "--episodes-per-cycle", "2", "--num-envs", "2", "--updates-per-cycle", "5", "--batch-size", "32",
    "--network.hidden_size", "16", "--network.hidden_layers", "2", "--test-episodes", "2",
    "--torch-threads", "1", "--replay.capacity_transitions", "20000", "--no-progress",
]  # fmt: skip


def rows(run: Path) -> list[dict[str, str]]:
    with open(run / "progress.csv", newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.mark.parametrize("precision", list(MatmulPrecision))
def test_resume_continues_bit_for_bit(tmp_path: Path, precision: MatmulPrecision) -> None:
    """Within one ``ddpg.matmul_precision`` a resumed run equals the straight one bit for bit."""
    straight, resumed = tmp_path / "straight", tmp_path / "resumed"
    tiny = [*TINY, "--ddpg.matmul_precision", precision.value]
    assert main([*tiny, "--epochs", "2", "--out", str(straight)]) == 0
    assert main([*tiny, "--epochs", "1", "--out", str(resumed), "--no-plot"]) == 0
    assert len(rows(resumed)) == 1
    assert main([*TINY, "--epochs", "2", "--out", str(resumed), "--resume"]) == 0
    assert load_checkpoint(resumed / "checkpoint.pt")["config"]["ddpg.matmul_precision"] == precision.value
    a, b = rows(straight), rows(resumed)
    assert len(a) == len(b) == 2
    for row_a, row_b in zip(a, b, strict=True):
        assert {k: v for k, v in row_a.items() if k != "wall_s"} == {k: v for k, v in row_b.items() if k != "wall_s"}
    state_a = load_checkpoint(straight / "checkpoint.pt")["core"]["agent"]
    state_b = load_checkpoint(resumed / "checkpoint.pt")["core"]["agent"]
    for network in ("actor", "critic", "actor_target", "critic_target"):
        for name, tensor in state_a[network].items():
            assert torch.equal(tensor, state_b[network][name]), f"{network}.{name} differs after resume"
    assert tuple(a[0]) == CSV_COLUMNS
    assert (straight / "config.yaml").is_file()
    png = (straight / "success.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000
