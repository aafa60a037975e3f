"""TensorBoard event files beside ``progress.csv``: ``tensorboard --logdir runs`` shows live curves.

Every run folder (train_local, the stack's learner node, and so compare/config_search, whose runs are
train_local runs) gets ``<run>/tensorboard/events.out.tfevents.*`` written by tensorboardX. Each new
``progress.csv`` row becomes one scalar per column, against ``env_steps``, flushed at once (so at
least every epoch); the CSV stays the source of truth. Tags:

    test/success, train/success, test/episodes                         the success rates
    learner/mean_q, learner/mean_abs_td, learner/critic_loss, learner/actor_loss
    replay/beta, replay/buffer_transitions, replay/buffer_fill         fill = transitions / capacity
    throughput/env_steps_per_s                                         Δenv_steps / Δwall_s between rows
    progress/epoch, progress/updates, progress/episodes, stack/*       counters

Events are written synchronously (tensorboardX's ``EventsWriter``, its record writer, not the
queued ``SummaryWriter`` whose ``flush`` does not wait for its queue), so a row is on disk when
:meth:`TensorBoardLog.log_rows` returns. Without tensorboardX installed the log is off (one notice on stderr); training is unaffected.
"""

from __future__ import annotations

import itertools
import math
import os
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pher_learner_node.run_folder import TENSORBOARD_FOLDER

FOLDER = TENSORBOARD_FOLDER
TAGS = {
    "test_success": "test/success",
    "train_success": "train/success",
    "test_episodes": "test/episodes",
    "mean_q": "learner/mean_q",
    "mean_abs_td": "learner/mean_abs_td",
    "critic_loss": "learner/critic_loss",
    "actor_loss": "learner/actor_loss",
    "beta": "replay/beta",
    "buffer_transitions": "replay/buffer_transitions",
    "epoch": "progress/epoch",
    "updates": "progress/updates",
    "episodes": "progress/episodes",
    "dropped_episodes": "stack/dropped_episodes",
    "weights_version": "stack/weights_version",
}
_OPENED = itertools.count()
SKIPPED = ("env_steps", "wall_s")
"""The x axis and the clock (the clock becomes ``throughput/env_steps_per_s``)."""


class TensorBoardLog:
    """Writes the rows of a run's CSV that it has not written yet; see the module docstring."""

    def __init__(self, run_dir: Path, capacity_transitions: int = 0, already_logged: int = 0) -> None:
        self.folder = run_dir / FOLDER
        self.capacity = capacity_transitions
        self.logged = already_logged
        """Rows already in the event files (a resumed run starts after its checkpoint's rows)."""
        self._writer: Any = None
        self._available = True

    def _open(self) -> Any:
        if self._writer is None and self._available:
            try:
                from tensorboardX.event_file_writer import EventsWriter
            except ImportError:
                self._available = False
                print("tensorboard log off: tensorboardX is not installed (pip install tensorboardX)", file=sys.stderr)
                return None
            self.folder.mkdir(parents=True, exist_ok=True)
            # a unique name even for two writers opened in the same second (a resume right after a run)
            self._writer = EventsWriter(str(self.folder / "events"), filename_suffix=f".{os.getpid()}.{next(_OPENED)}")
        return self._writer

    def _add_scalar(self, tag: str, value: float, step: int) -> None:
        from tensorboardX.proto.event_pb2 import Event
        from tensorboardX.summary import scalar

        self._writer.write_event(Event(wall_time=time.time(), step=step, summary=scalar(tag, value)))

    def log_rows(self, rows: Sequence[Mapping[str, float]]) -> int:
        """Write ``rows[self.logged:]`` and flush; returns how many were written."""
        new = rows[self.logged :]
        if not new or self._open() is None:
            return 0
        previous = rows[self.logged - 1] if self.logged else None
        for row in new:
            self._write_row(row, previous)
            previous = row
        self._writer.flush()
        self.logged = len(rows)
        return len(new)

    def _write_row(self, row: Mapping[str, float], previous: Mapping[str, float] | None) -> None:
        step = int(row.get("env_steps", 0))
        for name, value in row.items():
            if name in SKIPPED or not isinstance(value, int | float) or isinstance(value, bool):
                continue
            if math.isfinite(value):
                self._add_scalar(TAGS.get(name, f"other/{name}"), float(value), step)
        if self.capacity and "buffer_transitions" in row:
            self._add_scalar("replay/buffer_fill", min(1.0, row["buffer_transitions"] / self.capacity), step)
        if previous is not None:
            steps = row.get("env_steps", 0) - previous.get("env_steps", 0)
            seconds = row.get("wall_s", 0) - previous.get("wall_s", 0)
        else:
            steps, seconds = row.get("env_steps", 0), row.get("wall_s", 0)
        if seconds > 0:
            self._add_scalar("throughput/env_steps_per_s", steps / seconds, step)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None
