"""In-process PHER training: ``python -m pher_learner_node.training.train_local --env FetchReach-v4 --replay pher``.

Each epoch: ``cycles_per_epoch`` x (collect ``episodes_per_cycle`` episodes with ``num_envs``
lockstep envs and the exploring policy, then ``updates_per_cycle`` updates), then
``test_episodes`` deterministic episodes on separate test envs → test success (mean final
is_success). The run folder ``--out`` holds ``config.yaml``, ``progress.csv`` (one row per epoch),
``checkpoint.pt`` (after every epoch), ``tensorboard/`` (event files, :mod:`pher_learner_node.tensorboard_log`)
and ``success.png``. ``--resume`` reloads the checkpoint
(config, learner, envs, RNGs, CSV rows) and continues bit-for-bit; ``--epochs`` may then raise the
total. CLI: every config field as ``--<section>.<field>`` plus the short aliases below;
``--params-file config/env/<env>.yaml`` starts from a task overlay's ``/**`` parameters (the file
run_stack applies for that env), the command line overriding it.
"""

from __future__ import annotations

import argparse
import math
import random
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from pher_learner_node.agent.policy import ActorPolicy
from pher_learner_node.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from pher_learner_node.config import SPEED_ONLY_FIELDS, ConfigError, LearnerConfig, seed_of_test_episode
from pher_learner_node.front_door import (
    FrontDoorError,
    check_env_id,
    check_input_file,
    check_no_earlier_run,
    check_output_dir,
)
from pher_learner_node.learner.bag_ingest import BagIngestError, episodes_from_bags
from pher_learner_node.learner.core import LearnerCore
from pher_learner_node.params import (
    ParameterError,
    add_arguments,
    flatten,
    overrides_from_args,
    unflatten,
    unflatten_recorded,
)
from pher_learner_node.run_folder import (
    CHECKPOINT_NAME,
    PROGRESS_NAME,
    SUCCESS_PLOT_NAME,
    TRAIN_COLUMNS,
    epoch_row,
    write_config,
    write_progress,
)
from pher_learner_node.stack.settings import WILDCARD, SettingsError, read_params_file
from pher_learner_node.tensorboard_log import TensorBoardLog
from pher_learner_node.training.rollout import LockstepEnvs, task_info
from pher_learner_node.training.rollout_worker import RolloutProcess, Rollouts, RolloutSpec, Round
from pher_msgs_py.exit_codes import ExitCode
from pher_sim_node.envs import make_env

ALIASES = {
    "--env": "train.env_id",
    "--env-module": "train.env_module",
    "--replay": "replay.mode",
    "--seed": "train.seed",
    "--epochs": "train.epochs",
    "--cycles": "train.cycles_per_epoch",
    "--episodes-per-cycle": "train.episodes_per_cycle",
    "--num-envs": "train.num_envs",
    "--updates-per-cycle": "train.updates_per_cycle",
    "--test-episodes": "train.test_episodes",
    "--batch-size": "ddpg.batch_size",
    "--torch-threads": "train.torch_threads",
}


class LocalTrainer:
    """The in-process training loop around :class:`LearnerCore`."""

    def __init__(self, config: LearnerConfig, out_dir: str | Path) -> None:
        self.config = config
        self.out_dir = Path(out_dir)
        train = config.train
        torch.set_num_threads(train.torch_threads)
        random.seed(train.seed)
        spec = RolloutSpec(train.env_ref, tuple(train.seed * 1000 + i for i in range(train.num_envs)),
                           config.network, config.exploration, config.ddpg.observation_clip, (train.seed, 1),
                           train.torch_threads, train.env_processes)  # fmt: skip
        self.rollouts: Rollouts | RolloutProcess
        """Training rollouts: here, or in a child process beside the updates (``train.overlap_updates``)."""
        self._reward_env: Any = None
        if train.overlap_updates:
            self.rollouts = RolloutProcess(spec)
            self._reward_env = make_env(train.env_ref)  # compute_reward and dims; the child's envs stay there
            info = task_info(self._reward_env)
        else:
            self.rollouts = Rollouts(spec)
            info = self.rollouts.info
        self.info = info
        self.test_envs = LockstepEnvs(
            train.env_ref, [seed_of_test_episode(train.seed, i) for i in range(train.test_episodes)],
            train.env_processes,
        ) if train.test_episodes else None  # fmt: skip
        self.core = LearnerCore(config, info.dims, info.max_episode_steps, info.compute_reward, train.seed,
                                info.reward_bounds)  # fmt: skip
        self.policy = ActorPolicy(config.network, info.dims, config.exploration, config.ddpg.observation_clip)
        """The test episodes' policy (the training rollouts have their own)."""
        self.epoch = 0
        self.env_steps = 0
        self.env_failures = 0
        """Episodes lost to env failures over the run (training and test envs; kept in the checkpoint)."""
        self.wall_s = 0.0
        self.rows: list[dict[str, float]] = []
        self.tensorboard = TensorBoardLog(self.out_dir, config.replay.capacity_transitions)
        self.progress: Any = None
        """The tqdm bar while :meth:`train` runs (advanced once per cycle)."""

    # -- one epoch -----------------------------------------------------------------------------
    def _store(self, collected: Sequence[Round], train_success: list[float] | None = None) -> None:
        for episodes, success, failures in collected:
            self._report_env_failures("training", failures)
            for episode in episodes:
                self.core.add_episode(episode)
                self.env_steps += episode.steps
            if train_success is not None and not math.isnan(success):  # NaN: every env of the round failed
                train_success.append(success)

    def _report_env_failures(self, kind: str, failures: Sequence[tuple[int, str]]) -> None:
        """An env that failed on a step lost that episode (``rollout``'s module docstring): count it, say so."""
        for seed, why in failures:
            self.env_failures += 1
            line = f"train_local: {kind} env (seed {seed}) failed on a step, its episode left out: {why}"
            if self.progress is not None:
                self.progress.write(line, file=sys.stderr)  # above the bar, on stderr
            else:
                print(line, file=sys.stderr)

    def _cycle(self, train_success: list[float]) -> dict[str, float]:
        """One cycle: collect ``episodes_per_cycle`` episodes and run ``updates_per_cycle`` updates,
        one after the other, or side by side with ``train.overlap_updates`` (see its docstring)."""
        train = self.config.train
        self.rollouts.start(self.core.policy_tensors(), train.episodes_per_cycle // train.num_envs)
        if not train.overlap_updates or self.core.episodes == 0:
            self._store(self.rollouts.finish(), train_success)
            return self.core.update(train.updates_per_cycle)
        try:
            metrics = self.core.update(train.updates_per_cycle)
        finally:
            collected = self.rollouts.finish()  # stored after the updates, as the docstring says
        self._store(collected, train_success)
        return metrics

    def test_success(self) -> float:
        if self.test_envs is None:
            return float("nan")
        self.policy.load_tensors(self.core.policy_tensors())
        _, success = self.test_envs.run(lambda o, g: self.policy.act(o, g, explore=False))
        self._report_env_failures("test", self.test_envs.last_failures)
        return float(success.mean()) if success.size else float("nan")  # over the episodes that did not fail

    def run_epoch(self) -> dict[str, float]:
        train = self.config.train
        start = time.perf_counter()
        if self.core.episodes == 0 and train.warmup_episodes:
            self.rollouts.start(None, len(range(0, train.warmup_episodes, train.num_envs)), random_actions=True)
            self._store(self.rollouts.finish())
        sums: dict[str, float] = {}
        train_success: list[float] = []
        for _ in range(train.cycles_per_epoch):
            for name, value in self._cycle(train_success).items():
                sums[name] = sums.get(name, 0.0) + value
            if self.progress is not None:
                self.progress.update(1)
        success = self.test_success()
        self.epoch += 1
        self.wall_s += time.perf_counter() - start
        cycles = train.cycles_per_epoch
        row = self._row(success, train_success, {name: value / cycles for name, value in sums.items()})
        self.rows.append(row)
        return row

    # -- training from bags -------------------------------------------------------------------
    def ingest_bags(self, paths: Sequence[Path]) -> int:
        """Store the complete training episodes of recorded bags (see :mod:`pher_learner_node.learner.bag_ingest`)."""
        result = episodes_from_bags(paths, expected_steps=self.info.max_episode_steps)
        for problem in result.problems:
            print(f"--from-bag: skipped {problem}", file=sys.stderr)
        env_ids = {spec.env_id for spec in result.specs.values()}
        if env_ids and env_ids != {self.config.train.env_id}:
            raise BagIngestError(f"the bags hold {sorted(env_ids)}, this run trains {self.config.train.env_id}")
        stored = 0
        for assembled in result.episodes:
            if "eval" in assembled.sim_id:
                continue
            if assembled.episode.dims != self.core.dims:
                raise BagIngestError(
                    f"episode {assembled.episode_id} of {assembled.sim_id} has dims {assembled.episode.dims}, "
                    f"{self.config.train.env_id} has {self.core.dims}"
                )
            self.core.add_episode(assembled.episode)
            self.env_steps += assembled.episode.steps
            stored += 1
        if stored == 0:
            raise BagIngestError(f"no complete training episode in {[str(p) for p in paths]}")
        return stored

    def train_offline(self, updates: int) -> dict[str, float]:
        """``updates`` updates on the stored (bag) data only, then one test evaluation; returns the CSV row."""
        start = time.perf_counter()
        metrics = self.core.update(updates)
        success = self.test_success()
        self.epoch += 1
        self.wall_s += time.perf_counter() - start
        row = self._row(success, [], metrics)
        self.rows.append(row)
        return row

    def _row(
        self, test_success: float, train_successes: Sequence[float], metrics: dict[str, float]
    ) -> dict[str, float]:
        """The ``progress.csv`` row of the epoch just finished (:func:`pher_learner_node.run_folder.epoch_row`)."""
        return epoch_row(
            epoch=self.epoch,
            env_steps=self.env_steps,
            updates=self.core.updates,
            episodes=self.core.episodes,
            test_success=test_success,
            train_successes=train_successes,
            metrics=metrics,
            beta=self.config.replay.beta(self.core.updates),
            buffer_transitions=self.core.transitions_stored,
            wall_s=self.wall_s,
        )

    # -- persistence ---------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {
            "config": flatten(self.config),
            "core": self.core.state_dict(),
            "trainer": {
                "epoch": self.epoch,
                "env_steps": self.env_steps,
                "env_failures": self.env_failures,
                "wall_s": self.wall_s,
                "rows": self.rows,
                **self.rollouts.state(),  # "rollout_rng" and "envs"
                "python_rng": random.getstate(),
                "test_envs": self.test_envs.state() if self.test_envs is not None else None,
            },
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.core.load_state_dict(state["core"])
        trainer = state["trainer"]
        self.epoch = int(trainer["epoch"])
        self.env_steps = int(trainer["env_steps"])
        self.env_failures = int(trainer.get("env_failures", 0))  # absent from checkpoints of older versions: 0
        self.wall_s = float(trainer["wall_s"])
        self.rows = [dict(row) for row in trainer["rows"]]
        self.tensorboard.logged = len(self.rows)  # the resumed rows are in the earlier event files
        self.rollouts.load_state(trainer)
        random.setstate(trainer["python_rng"])
        if self.test_envs is not None:
            self.test_envs.load_state(trainer["test_envs"])

    def save(self) -> None:
        save_checkpoint(self.out_dir / CHECKPOINT_NAME, self.state_dict())
        write_progress(self.out_dir, self.rows, TRAIN_COLUMNS)
        self.tensorboard.log_rows(self.rows)

    def train(self, show_progress: bool = True) -> list[dict[str, float]]:
        """Run until ``train.epochs`` epochs are done, checkpointing after each."""
        from tqdm import tqdm

        train = self.config.train
        total = train.epochs * train.cycles_per_epoch
        with tqdm(total=total, initial=self.epoch * train.cycles_per_epoch, disable=not show_progress,
                  desc=f"{train.env_id} {self.config.replay.mode.value}", unit="cycle") as bar:  # fmt: skip
            self.progress = bar
            while self.epoch < train.epochs:
                row = self.run_epoch()
                bar.set_postfix(epoch=self.epoch, success=f"{row['test_success']:.2f}", steps=self.env_steps)
                self.save()
            self.progress = None
        return self.rows

    def close(self) -> None:
        self.rollouts.close()
        if self._reward_env is not None:
            self._reward_env.close()
        self.tensorboard.close()
        if self.test_envs is not None:
            self.test_envs.close()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m pher_learner_node.training.train_local", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False,
    )  # fmt: skip
    parser.add_argument("--out", required=True, type=Path, help="run folder (created)")
    parser.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--no-plot", action="store_true", help="skip success.png at the end")
    parser.add_argument(
        "--from-bag", nargs="+", type=Path, default=None, metavar="DIR",
        help="pre-fill the replay buffer with the complete episodes of these recorded bags (pher-record / "
        "run_stack --record), assembled exactly as the live learner does; episodes of eval sims (sim id "
        "containing 'eval') are left out. Not repeated on --resume (they are in the checkpoint).",
    )  # fmt: skip
    parser.add_argument(
        "--offline-updates", type=int, default=0, metavar="N",
        help="with --from-bag: N updates on the bag data alone (no env interaction) instead of online epochs; "
        "then one evaluation row is written",
    )  # fmt: skip
    parser.add_argument(
        "--params-file", type=Path, default=None, metavar="YAML",
        help="a ROS params file, e.g. a task overlay config/env/<env>.yaml: its /** (LearnerConfig) parameters "
        "replace the defaults, the options on this command line replace those; other node entries are ignored",
    )  # fmt: skip
    add_arguments(parser, LearnerConfig, ALIASES)
    return parser


def config_overrides(args: argparse.Namespace) -> dict[str, object]:
    """Flat config values: the ``--params-file``'s ``/**`` entries, then the command line's on top."""
    overrides: dict[str, object] = {}
    if args.params_file is not None:
        overrides.update(read_params_file(args.params_file).get(WILDCARD, {}))
    overrides.update(overrides_from_args(args, LearnerConfig))
    return overrides


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        overrides = config_overrides(args)
        unflatten(LearnerConfig, overrides)
    except (SettingsError, ParameterError, ConfigError) as error:
        print(f"train_local: error: {error}", file=sys.stderr)
        return ExitCode.CONFIG_ERROR
    out: Path = args.out
    try:  # before anything is built or written: one line, exit 2
        if args.resume:
            check_input_file(out / CHECKPOINT_NAME, "--resume")
        else:
            check_env_id(str(overrides.get("train.env_id", LearnerConfig().train.env_id)),
                         module=str(overrides.get("train.env_module", "")))  # fmt: skip
            check_no_earlier_run(out)
        if args.offline_updates and not args.from_bag:
            raise FrontDoorError("--offline-updates needs --from-bag")
        for bag in args.from_bag or []:
            if not bag.is_dir():
                raise FrontDoorError(f"--from-bag {bag}: no such folder")
        check_output_dir(out)  # last: it creates the run folder
    except FrontDoorError as error:
        print(f"train_local: error: {error}", file=sys.stderr)
        return ExitCode.CONFIG_ERROR
    state: dict[str, Any] | None = None
    if args.resume:
        try:
            state = load_checkpoint(out / CHECKPOINT_NAME)
        except CheckpointError as error:
            print(f"train_local: error: --resume: {error}", file=sys.stderr)
            return ExitCode.CONFIG_ERROR
        config = unflatten_recorded(LearnerConfig, state["config"])
        adjustable = {"train.epochs", *SPEED_ONLY_FIELDS}
        changed = {k: v for k, v in overrides.items() if k not in adjustable and flatten(config)[k] != v}
        if changed:
            print(f"--resume keeps the run's config; ignoring {changed}", file=sys.stderr)
        adjusted = {k: v for k, v in overrides.items() if k in adjustable}
        if adjusted:
            config = unflatten(LearnerConfig, adjusted, base=config)
    else:
        config = unflatten(LearnerConfig, overrides)
    out.mkdir(parents=True, exist_ok=True)
    write_config(out, flatten(config))
    trainer = LocalTrainer(config, out)
    try:
        if state is not None:
            trainer.load_state_dict(state)
        elif args.from_bag:
            try:
                ingested = trainer.ingest_bags(args.from_bag)
            except BagIngestError as error:
                print(f"--from-bag: {error}", file=sys.stderr)
                return ExitCode.CONFIG_ERROR
            print(f"--from-bag: stored {ingested} episode(s)", file=sys.stderr)
        if args.offline_updates:
            rows = [trainer.train_offline(args.offline_updates)]
            trainer.save()
        else:
            rows = trainer.train(show_progress=not args.no_progress)
    finally:
        trainer.close()
    if trainer.env_failures:
        print(f"train_local: {trainer.env_failures} episode(s) lost to env failures in this run", file=sys.stderr)
    if not args.no_plot and rows:
        from pher_learner_node.plotting import plot_success

        plot_success([out / PROGRESS_NAME], out / SUCCESS_PLOT_NAME,
                     f"{config.train.env_id} {config.replay.mode.value} seed {config.train.seed}")  # fmt: skip
    if rows:
        last = rows[-1]
        print(f"epoch {last['epoch']} env_steps {last['env_steps']} test_success {last['test_success']:.3f} "
              f"wall_s {last['wall_s']:.1f}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
