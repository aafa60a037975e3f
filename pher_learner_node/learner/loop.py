"""The learner node's ROS-free training loop: episodes in, updates, weights, epochs and evaluation out.

Threads. The node's executor thread assembles episodes and calls :meth:`LearnerLoop.submit_training`
/ :meth:`LearnerLoop.submit_eval` (cheap, thread-safe). One training thread runs :meth:`LearnerLoop.run`
and is the only one that touches the :class:`LearnerCore` (so no lock is held across an update, and
subscription callbacks are never starved: torch releases the GIL in its kernels).

Schedule (the same accounting as the in-process trainer, ``train_local``; E = episodes per epoch):

    E                  = train.cycles_per_epoch · train.episodes_per_cycle
    updates_due(n)     = ⌊ max(0, n - train.warmup_episodes) · updates_per_cycle / episodes_per_cycle ⌋
                         after n training episodes were stored
    epoch k ends       when n ≥ warmup + k·E episodes are stored and updates ≥ updates_due(warmup + k·E)

The loop stores one queued episode, then does the updates it makes due, one at a time, then stores
the next, so the update-to-data ratio is exactly the trainer's (the trainer stores a cycle's episodes
then does its updates; the totals agree at every cycle boundary). Weights are published every
``weights_interval`` updates (default ``train.updates_per_cycle``: the trainer refreshes its actor once
per cycle). At the end of epoch k the actor is snapshotted; evaluation round k asks the policy (weights
metadata ``eval_round``, ``eval_episodes``) to run ``train.test_episodes`` deterministic episodes on
the eval sim(s) with that snapshot. ``test_success`` of epoch k = mean final ``is_success`` of those
episodes. Rounds run one at a time, in epoch order, while training goes on; a round that makes no
progress for ``eval_round_timeout_s`` is re-requested for its missing episodes. The epoch's CSV row
is written when its round completes. After the last epoch's boundary no more episodes are stored, and
the weights metadata ``training_done = 1`` tells the policy to start no more training episodes (the
CPU goes to the last evaluation).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from pher_learner_node.checkpoint import save_checkpoint
from pher_learner_node.config import ConfigError, LearnerConfig
from pher_learner_node.episode import Episode
from pher_learner_node.learner.core import LearnerCore
from pher_learner_node.params import flatten
from pher_learner_node.run_folder import CHECKPOINT_NAME, METRICS, STACK_COLUMNS, epoch_row, write_progress
from pher_learner_node.tensorboard_log import TensorBoardLog
from pher_msgs_py import LearnerStats, WeightsPayload
from pher_msgs_py.weights import INCARNATION_KEY

LOOP_STATE_VERSION = 1


@dataclass(frozen=True)
class LoopSettings:
    """Node-only knobs of the loop (the algorithm's hyperparameters are the LearnerConfig)."""

    weights_interval: int = 0
    """Publish weights every this many updates; 0: train.updates_per_cycle (the trainer's refresh)."""
    checkpoint_period_s: float = 120.0
    """Seconds between periodic checkpoints (also one at every epoch end and on shutdown); 0: only those."""
    eval_round_timeout_s: float = 10.0
    """Re-request (for its missing episodes) an evaluation round that made no progress for this long:
    an eval episode lost on the way (a dropped record) would otherwise stall the round."""

    def __post_init__(self) -> None:
        if self.weights_interval < 0:
            raise ConfigError(f"weights_interval must be >= 0, got {self.weights_interval}")
        if not (math.isfinite(self.checkpoint_period_s) and self.checkpoint_period_s >= 0):
            raise ConfigError(f"checkpoint_period_s must be >= 0, got {self.checkpoint_period_s}")
        if not (math.isfinite(self.eval_round_timeout_s) and self.eval_round_timeout_s > 0):
            raise ConfigError(f"eval_round_timeout_s must be > 0, got {self.eval_round_timeout_s}")


def episodes_per_epoch(config: LearnerConfig) -> int:
    return config.train.cycles_per_epoch * config.train.episodes_per_cycle


def updates_due(config: LearnerConfig, episodes_stored: int) -> int:
    """Updates owed after ``episodes_stored`` training episodes (see the module docstring)."""
    train = config.train
    return max(0, episodes_stored - train.warmup_episodes) * train.updates_per_cycle // train.episodes_per_cycle


def epoch_end_episodes(config: LearnerConfig, epoch: int) -> int:
    """Training episodes stored when epoch ``epoch`` (1-based) ends."""
    return config.train.warmup_episodes + epoch * episodes_per_epoch(config)


@dataclass
class EvalRound:
    """Evaluation of one epoch's snapshot."""

    epoch: int
    tensors: dict[str, npt.NDArray[Any]]
    row: dict[str, float]
    successes: list[float] = field(default_factory=list)
    request_id: int = 0
    requested_at: float = 0.0


class LearnerLoop:
    """See the module docstring. ``publish_weights`` is called from the training thread."""

    def __init__(
        self,
        config: LearnerConfig,
        core: LearnerCore,
        publish_weights: Callable[[WeightsPayload], None],
        out_dir: Path | None = None,
        settings: LoopSettings | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.config = config
        self.core = core
        self.publish_weights = publish_weights
        self.out_dir = out_dir
        self.settings = settings or LoopSettings()
        self.clock = clock
        self.weights_interval = self.settings.weights_interval or max(1, config.train.updates_per_cycle)
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._training_inbox: deque[Episode] = deque()
        self._eval_inbox: deque[float] = deque()
        # counters (written by the training thread, read by the stats timer)
        self._store_lock = threading.Lock()
        """Held while an episode goes into the replay and its counters move, and while ``stats`` reads them,
        so that a snapshot never has the new transitions without the new episode (regression: the stats
        timer once read 1,000 transitions with 19 episodes of 50 steps, between the two writes)."""
        self.episodes_stored = 0
        self.env_steps = 0
        self.epoch = 0
        """Epochs whose evaluation is complete (the CSV has this many rows)."""
        self.boundaries = 0
        """Epochs whose training is complete."""
        self.weights_version = 0
        self.incarnation_ns = time.time_ns()
        """This process's start: orders its weights after every earlier learner's (``WeightsPayload.order``);
        not restored from a checkpoint, whose ``weights_version`` may be below what a predecessor published."""
        self.test_success = math.nan
        self.test_episodes = 0
        self.episodes_ignored = 0
        self.rows: list[dict[str, float]] = []
        self.tensorboard = (TensorBoardLog(out_dir, config.replay.capacity_transitions)
                            if out_dir is not None else None)  # fmt: skip
        self.last_metrics: dict[str, float] = {}
        self.dropped_episodes: Callable[[], int] = lambda: 0
        self._epoch_sums: dict[str, float] = {}
        self._epoch_updates = 0
        self._epoch_train_success: list[float] = []
        self._rounds: deque[EvalRound] = deque()
        self._next_request_id = 1
        self._wall_offset = 0.0
        self._started = clock()
        self._last_checkpoint = clock()
        self._rate_mark = (clock(), 0)
        self.updates_per_s = math.nan

    # -- producer side (any thread) ----------------------------------------------------------------
    def submit_training(self, episode: Episode) -> None:
        with self._wake:
            self._training_inbox.append(episode)
            self._wake.notify()

    def submit_eval(self, success: bool) -> None:
        with self._wake:
            self._eval_inbox.append(1.0 if success else 0.0)
            self._wake.notify()

    @property
    def queued_episodes(self) -> int:
        return len(self._training_inbox)

    @property
    def finished(self) -> bool:
        return self.epoch >= self.config.train.epochs

    @property
    def training_done(self) -> bool:
        return self.boundaries >= self.config.train.epochs

    def wall_s(self) -> float:
        return self._wall_offset + self.clock() - self._started

    # -- training thread -----------------------------------------------------------------------------
    def work_once(self) -> bool:
        """Do one unit of work (an eval result, an update, or storing an episode); False if idle."""
        self._drain_eval()
        self._check_round_timeout()
        if not self.training_done and self.core.updates < updates_due(self.config, self.episodes_stored):
            self._update()
            self._check_boundary()
            return True
        with self._lock:
            episode = self._training_inbox.popleft() if self._training_inbox else None
        if episode is None:
            return False
        if self.training_done:
            self.episodes_ignored += 1
            return True
        with self._store_lock:
            self.core.add_episode(episode)
            self.episodes_stored += 1
            self.env_steps += episode.steps
        self._epoch_train_success.append(float(episode.is_success[-1]))
        self._check_boundary()
        return True

    def run(self, stop: threading.Event) -> None:
        """Work until ``stop`` is set; checkpoints periodically and once more at the end."""
        try:
            while not stop.is_set():
                if not self.work_once():
                    with self._wake:
                        if not self._training_inbox and not self._eval_inbox:
                            self._wake.wait(timeout=0.05)
                self._maybe_checkpoint()
        finally:
            if self.out_dir is not None:
                self.save_checkpoint()

    def wake(self) -> None:
        with self._wake:
            self._wake.notify_all()

    def _update(self) -> None:
        metrics = self.core.update(1)
        self.last_metrics = metrics
        for name in METRICS:
            self._epoch_sums[name] = self._epoch_sums.get(name, 0.0) + metrics[name]
        self._epoch_updates += 1
        if self.core.updates % self.weights_interval == 0:
            self._publish(self.core.policy_tensors())
        now = self.clock()
        mark_time, mark_updates = self._rate_mark
        if now - mark_time >= 2.0:
            self.updates_per_s = (self.core.updates - mark_updates) / (now - mark_time)
            self._rate_mark = (now, self.core.updates)

    def _publish(self, tensors: Mapping[str, npt.NDArray[Any]]) -> None:
        self.weights_version += 1
        active = self._rounds[0] if self._rounds else None
        metadata: dict[str, str | int | float] = {
            "updates": self.core.updates,
            "episodes_consumed": self.episodes_stored,
            "backlog_episodes": self.queued_episodes,
            "eval_round": active.request_id if active is not None and active.request_id else 0,
            "eval_episodes": (self.config.train.test_episodes - len(active.successes)) if active is not None else 0,
            "env_id": self.config.train.env_id,
            "training_done": int(self.training_done),
            INCARNATION_KEY: self.incarnation_ns,
        }
        self.publish_weights(WeightsPayload(self.weights_version, dict(tensors), metadata))

    def _check_boundary(self) -> None:
        epoch = self.boundaries + 1
        if epoch > self.config.train.epochs:
            return
        end = epoch_end_episodes(self.config, epoch)
        if self.episodes_stored < end or self.core.updates < updates_due(self.config, end):
            return
        self.boundaries = epoch
        count = max(1, self._epoch_updates)
        row = epoch_row(  # test_success and wall_s are set when the epoch's evaluation round completes
            epoch=epoch,
            env_steps=self.env_steps,
            updates=self.core.updates,
            episodes=self.episodes_stored,
            test_success=math.nan,
            train_successes=self._epoch_train_success,
            metrics={name: total / count for name, total in self._epoch_sums.items()},
            beta=self.config.replay.beta(self.core.updates),
            buffer_transitions=self.core.transitions_stored,
            wall_s=math.nan,
        )
        row["weights_version"] = self.weights_version
        self._epoch_sums, self._epoch_updates, self._epoch_train_success = {}, 0, []
        self._rounds.append(EvalRound(epoch, dict(self.core.policy_tensors()), row))
        if self.config.train.test_episodes == 0:
            self._complete_round()
        elif len(self._rounds) == 1:
            self._request_round()
        if self.out_dir is not None:
            self.save_checkpoint()

    def _request_round(self) -> None:
        active = self._rounds[0]
        # Ids only grow, also across learner restarts (wall-clock milliseconds), so a policy that has
        # served a round of a previous learner process still sees every new request as new.
        active.request_id = max(self._next_request_id, int(time.time() * 1000))
        self._next_request_id = active.request_id + 1
        active.requested_at = self.clock()
        self._publish(active.tensors)

    def _drain_eval(self) -> None:
        while True:
            with self._lock:
                if not self._eval_inbox:
                    return
                success = self._eval_inbox.popleft()
            if not self._rounds or not self._rounds[0].request_id:
                continue  # an eval episode outside any round (e.g. a respawned policy's leftovers)
            active = self._rounds[0]
            active.successes.append(success)
            active.requested_at = self.clock()
            if len(active.successes) >= self.config.train.test_episodes:
                self._complete_round()

    def _check_round_timeout(self) -> None:
        active = self._rounds[0] if self._rounds else None
        if (
            active is not None
            and active.request_id
            and self.clock() - active.requested_at > self.settings.eval_round_timeout_s
        ):
            self._request_round()

    def _complete_round(self) -> None:
        done = self._rounds.popleft()
        success = float(np.mean(done.successes)) if done.successes else math.nan
        self.test_success = success
        self.test_episodes += len(done.successes)
        row = dict(done.row)
        row.update(
            test_success=success,
            test_episodes=len(done.successes),
            wall_s=round(self.wall_s(), 3),
            dropped_episodes=self.dropped_episodes(),
        )
        self.rows.append(row)
        self.epoch = done.epoch
        if self.out_dir is not None:
            write_progress(self.out_dir, self.rows, STACK_COLUMNS)
        if self.tensorboard is not None:
            self.tensorboard.log_rows(self.rows)
        if self._rounds and self.config.train.test_episodes:
            self._request_round()

    # -- stats -----------------------------------------------------------------------------------
    def stats(self, dropped: Mapping[str, int]) -> LearnerStats:
        core = self.core
        capacity = self.config.replay.capacity_transitions
        with self._store_lock:  # one consistent snapshot of the buffer and its counters
            env_steps, episodes_stored, transitions_stored = (
                self.env_steps,
                self.episodes_stored,
                core.transitions_stored,
            )
        return LearnerStats(
            updates=core.updates,
            env_steps=env_steps,
            episodes_stored=episodes_stored,
            transitions_stored=transitions_stored,
            buffer_fill=min(1.0, transitions_stored / capacity),
            mean_abs_td=self.last_metrics.get("mean_abs_td", math.nan),
            mean_q=self.last_metrics.get("mean_q", math.nan),
            epoch=self.epoch,
            test_success=self.test_success,
            test_episodes=self.test_episodes,
            dropped_incomplete=dropped.get("incomplete", 0),
            dropped_out_of_order=dropped.get("out_of_order", 0),
            dropped_duplicate=dropped.get("duplicate", 0),
            dropped_malformed=dropped.get("malformed", 0),
            weights_version=self.weights_version,
            updates_per_s=self.updates_per_s,
            wall_s=self.wall_s(),
        )

    # -- persistence -----------------------------------------------------------------------------
    def _maybe_checkpoint(self) -> None:
        period = self.settings.checkpoint_period_s
        if self.out_dir is not None and period > 0 and self.clock() - self._last_checkpoint >= period:
            self.save_checkpoint()

    def state_dict(self) -> dict[str, Any]:
        return {
            "config": flatten(self.config),
            "core": self.core.state_dict(),
            "loop": {
                "version": LOOP_STATE_VERSION,
                "episodes_stored": self.episodes_stored,
                "env_steps": self.env_steps,
                "epoch": self.epoch,
                "boundaries": self.boundaries,
                "weights_version": self.weights_version,
                "test_success": self.test_success,
                "test_episodes": self.test_episodes,
                "rows": self.rows,
                "wall_s": self.wall_s(),
                "epoch_sums": self._epoch_sums,
                "epoch_updates": self._epoch_updates,
                "epoch_train_success": self._epoch_train_success,
                "rounds": [
                    {"epoch": r.epoch, "tensors": r.tensors, "row": r.row, "successes": r.successes}
                    for r in self._rounds
                ],
            },
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Resume: the core bit-for-bit; pending evaluation rounds are re-requested from scratch."""
        loop = state["loop"]
        if loop.get("version") != LOOP_STATE_VERSION:
            raise ValueError(f"learner loop state version {loop.get('version')!r}, expected {LOOP_STATE_VERSION}")
        self.core.load_state_dict(state["core"])
        self.episodes_stored = int(loop["episodes_stored"])
        self.env_steps = int(loop["env_steps"])
        self.epoch = int(loop["epoch"])
        self.boundaries = int(loop["boundaries"])
        self.weights_version = int(loop["weights_version"])
        self.test_success = float(loop["test_success"])
        self.test_episodes = int(loop["test_episodes"])
        self.rows = [dict(row) for row in loop["rows"]]
        if self.tensorboard is not None:
            self.tensorboard.logged = len(self.rows)  # the resumed rows are in the earlier event files
        self._wall_offset = float(loop["wall_s"])
        self._started = self.clock()
        self._epoch_sums = dict(loop["epoch_sums"])
        self._epoch_updates = int(loop["epoch_updates"])
        self._epoch_train_success = list(loop["epoch_train_success"])
        self._rounds = deque(EvalRound(int(r["epoch"]), dict(r["tensors"]), dict(r["row"]), []) for r in loop["rounds"])
        if self._rounds:
            self._request_round()
        else:
            self._publish(self.core.policy_tensors())  # the policy acts with the resumed actor at once

    def save_checkpoint(self) -> None:
        assert self.out_dir is not None
        save_checkpoint(self.out_dir / CHECKPOINT_NAME, self.state_dict())
        self._last_checkpoint = self.clock()
