"""A run folder: what train_local and the learner node write, and what compare.py, config_search.py and the
figure scripts read. Written once here, so the two trainers cannot drift apart and the readers know every file.

Layout::

    <run>/config.yaml      the LearnerConfig, nested by section (``{"replay": {"alpha": 0.6}, ...}``)
    <run>/progress.csv     one row per finished epoch: TRAIN_COLUMNS (train_local), STACK_COLUMNS (the stack)
    <run>/checkpoint.pt    the resumable state, rewritten after every epoch (``pher_learner_node.checkpoint``)
    <run>/tensorboard/     TensorBoard event files of the same rows (``pher_learner_node.tensorboard_log``)
    <run>/summary.json     run_stack's end-of-run summary (children, exit codes, drops)
    <run>/success.png      test success against env steps, drawn at the end

The stack's columns are train_local's, in the same order and with the same meaning, followed by its own; so a
reader of train_local runs (``experiments.aggregate.read_run_csv``) reads a stack run as well.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

CONFIG_NAME = "config.yaml"
PROGRESS_NAME = "progress.csv"
CHECKPOINT_NAME = "checkpoint.pt"
TENSORBOARD_FOLDER = "tensorboard"
SUMMARY_NAME = "summary.json"
SUCCESS_PLOT_NAME = "success.png"

METRICS = ("mean_q", "mean_abs_td", "critic_loss", "actor_loss")
"""The update statistics of an epoch, each the mean over its updates (NaN before the first update)."""
TRAIN_COLUMNS = (
    "epoch", "env_steps", "updates", "episodes", "test_success", "train_success", *METRICS,
    "beta", "buffer_transitions", "wall_s",
)  # fmt: skip
"""The columns of every run's ``progress.csv``, in this order."""
STACK_COLUMNS = (*TRAIN_COLUMNS, "test_episodes", "dropped_episodes", "weights_version")
"""The learner node's columns: train_local's, then the evaluation episodes it got, the episodes lost on the way
and the weights version of the epoch's evaluation."""
REQUIRED_COLUMNS = ("epoch", "env_steps", "test_success")
"""What a reader of learning curves needs."""


def epoch_row(
    *,
    epoch: int,
    env_steps: int,
    updates: int,
    episodes: int,
    test_success: float,
    train_successes: Sequence[float],
    metrics: Mapping[str, float],
    beta: float,
    buffer_transitions: int,
    wall_s: float,
) -> dict[str, float]:
    """One ``progress.csv`` row of :data:`TRAIN_COLUMNS`.

    ``train_success`` is the mean of ``train_successes`` (NaN if none), each metric is ``metrics[name]``
    (NaN if absent), and ``wall_s`` is rounded to milliseconds.
    """
    return {
        "epoch": epoch,
        "env_steps": env_steps,
        "updates": updates,
        "episodes": episodes,
        "test_success": test_success,
        "train_success": math.fsum(train_successes) / len(train_successes) if train_successes else math.nan,
        **{name: metrics.get(name, math.nan) for name in METRICS},
        "beta": beta,
        "buffer_transitions": buffer_transitions,
        "wall_s": round(wall_s, 3),
    }


def write_progress(folder: Path, rows: Sequence[Mapping[str, float]], columns: Sequence[str]) -> None:
    """(Re)write ``folder/progress.csv`` with ``columns`` as header: a temporary file, then an atomic rename."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / PROGRESS_NAME
    temporary = path.with_name(f".{path.name}.tmp")
    with open(temporary, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(columns), extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    temporary.replace(path)


def read_progress(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    """The header and the rows (as text) of a ``progress.csv``; OSError if it cannot be read."""
    with open(path, newline="") as handle:
        reader = csv.DictReader(handle)
        rows = list(reader)
        return list(reader.fieldnames or []), rows


def finished_epochs(folder: Path) -> int:
    """Rows in ``folder/progress.csv``, the epochs the run has finished (0 if there is no such file)."""
    path = folder / PROGRESS_NAME
    return len(read_progress(path)[1]) if path.is_file() else 0


def nested(flat: Mapping[str, Any]) -> dict[str, Any]:
    """``{"replay.alpha": 1}`` → ``{"replay": {"alpha": 1}}`` (the layout of ``config.yaml``)."""
    tree: dict[str, Any] = {}
    for key, value in flat.items():
        section, name = key.split(".", 1)
        tree.setdefault(section, {})[name] = value
    return tree


def flat_config(config_text: str) -> dict[str, Any]:
    """A ``config.yaml``'s text as a flat ``{"section.field": value}`` mapping (the inverse of :func:`nested`)."""
    tree = yaml.safe_load(config_text) or {}
    return {f"{section}.{name}": value for section, fields in tree.items() for name, value in fields.items()}


def write_config(folder: Path, flat: Mapping[str, Any]) -> None:
    """Write ``folder/config.yaml`` from a flat config (``params.flatten`` of a LearnerConfig)."""
    (folder / CONFIG_NAME).write_text(yaml.safe_dump(nested(flat), sort_keys=False))
