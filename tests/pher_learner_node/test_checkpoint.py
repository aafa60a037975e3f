"""Checkpoints: round trip, atomic replace, rejection of bad files."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import torch

from pher_learner_node.checkpoint import VERSION, CheckpointError, load_checkpoint, save_checkpoint


class Unpicklable:
    def __reduce__(self) -> tuple[object, ...]:
        raise RuntimeError("cannot pickle this")


class Arbitrary:
    pass


def payload() -> dict[str, object]:
    rng = np.random.default_rng(0)
    return {
        "array": rng.standard_normal((3, 4)).astype(np.float32),
        "flags": np.array([True, False]),
        "tensor": torch.arange(5),
        "nested": {"rng": rng.bit_generator.state, "list": [1, 2.5, "x"], "tuple": (1, (2, 3))},
        "big": 2**100 + 7,
        "scalar": np.float64(1.5),
    }


def test_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "run" / "checkpoint.pt"
    save_checkpoint(path, payload())
    loaded = load_checkpoint(path)
    original = payload()
    assert loaded["array"].dtype == np.float32 and np.array_equal(loaded["array"], original["array"])
    assert loaded["flags"].tolist() == [True, False]
    assert torch.equal(loaded["tensor"], original["tensor"])
    assert loaded["nested"]["rng"] == original["nested"]["rng"]  # type: ignore[index]
    assert loaded["nested"]["tuple"] == (1, (2, 3)) and loaded["big"] == 2**100 + 7
    assert loaded["scalar"] == 1.5 and isinstance(loaded["scalar"], float)
    assert [p.name for p in path.parent.iterdir()] == ["checkpoint.pt"], "no temporary file left"


def test_failed_write_keeps_the_previous_checkpoint(tmp_path: Path) -> None:
    path = tmp_path / "checkpoint.pt"
    save_checkpoint(path, {"epoch": 1})
    before = path.read_bytes()
    with pytest.raises(RuntimeError, match="cannot pickle"):
        save_checkpoint(path, {"epoch": 2, "bad": Unpicklable()})
    assert path.read_bytes() == before
    assert load_checkpoint(path) == {"epoch": 1}
    assert sorted(os.listdir(tmp_path)) == ["checkpoint.pt"]


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match="no checkpoint file at"):
        load_checkpoint(tmp_path / "absent.pt")


def test_truncated_file_is_reported_as_corrupted(tmp_path: Path) -> None:
    path = tmp_path / "checkpoint.pt"
    save_checkpoint(path, payload())
    path.write_bytes(path.read_bytes()[:200])
    with pytest.raises(CheckpointError, match="corrupted"):
        load_checkpoint(path)


def test_pickled_objects_are_never_loaded(tmp_path: Path) -> None:
    path = tmp_path / "evil.pt"
    torch.save({"schema": "pher_learner_checkpoint", "version": VERSION, "payload": {"x": Arbitrary()}}, path)
    with pytest.raises(CheckpointError, match="corrupted or not a torch file"):
        load_checkpoint(path)


def test_a_bad_file_is_reported_in_one_line_without_torchs_advice(tmp_path: Path) -> None:
    """A corrupted checkpoint's error is one line without torch's weights-only paragraph (six lines, advising
    ``weights_only=False``), so the learner node's start-up error stays one line."""
    garbage, evil = tmp_path / "garbage.pt", tmp_path / "evil.pt"
    garbage.write_bytes(b"not a checkpoint")
    torch.save({"schema": "pher_learner_checkpoint", "version": VERSION, "payload": {"x": Arbitrary()}}, evil)
    for path, reason in (
        (garbage, "UnpicklingError: Unsupported operand"),
        (evil, "UnpicklingError: Unsupported global"),
    ):
        with pytest.raises(CheckpointError) as caught:
            load_checkpoint(path)
        message = str(caught.value)
        assert "\n" not in message and reason in message and "weights_only" not in message, message


def test_wrong_schema_or_version(tmp_path: Path) -> None:
    path = tmp_path / "checkpoint.pt"
    torch.save({"schema": "pher_learner_checkpoint", "version": VERSION + 1, "payload": {}}, path)
    with pytest.raises(CheckpointError, match=f"schema version {VERSION + 1}"):
        load_checkpoint(path)
    torch.save({"weights": torch.zeros(2)}, path)
    with pytest.raises(CheckpointError, match="has schema None"):
        load_checkpoint(path)
