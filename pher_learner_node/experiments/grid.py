"""A resumable grid of replay modes x seeds on one env, each cell one ``train_local`` run folder.

Layout::

    GRID_DIR/grid.yaml                 env, modes, seeds, epochs, extra train_local arguments
    GRID_DIR/<mode>/seed<k>/           a train_local run folder (config.yaml, progress.csv,
                                       checkpoint.pt, train.log)

A run's state comes from its own files: *done* if ``progress.csv`` has ``epochs`` rows, *resume*
if a ``checkpoint.pt`` exists (then ``train_local --resume --epochs N`` continues it bit-for-bit
from its last finished epoch), otherwise *new*. Rerunning the same grid command therefore skips
finished runs and continues interrupted ones; raising the budget extends finished runs. The extra
train_local arguments are fixed when the grid is created: rerunning with other ones raises
:class:`GridError` instead of silently mixing configs.

The env-step budget is turned into epochs with the run's config:
``epochs = ceil((budget - warmup_episodes T) / (cycles_per_epoch episodes_per_cycle T))`` where
T is the env's ``max_episode_steps``.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from enum import Enum
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

import yaml

from pher_learner_node.config import SPEED_ONLY_FIELDS
from pher_learner_node.experiments.grid_progress import GridProgress
from pher_learner_node.run_folder import CHECKPOINT_NAME, CONFIG_NAME, finished_epochs, flat_config

if TYPE_CHECKING:
    from pher_learner_node.config import LearnerConfig

REPOSITORY = Path(__file__).resolve().parents[2]
RESULTS_ROOT = REPOSITORY / "docs" / "results"
"""The committed results: one folder per grid (``runs/<mode>/seed<k>/progress.csv``, ``table.md``, the figure)."""
GRID_FILE = "grid.yaml"
LOG_NAME = "train.log"


class GridError(RuntimeError):
    """A grid folder is inconsistent with the command that (re)runs it, or a run failed."""


class RunState(Enum):
    """What a grid cell needs."""

    NEW = "new"
    """No checkpoint: start from scratch."""
    RESUME = "resume"
    """A checkpoint with fewer epochs than the budget: ``--resume``."""
    DONE = "done"
    """The budget's epochs are in progress.csv."""


@dataclass(frozen=True)
class GridSpec:
    """One env, its modes and seeds, the epoch budget and the extra train_local arguments."""

    env_id: str
    modes: tuple[str, ...]
    seeds: tuple[int, ...]
    epochs: int
    extra_args: tuple[str, ...] = ()
    """Passed verbatim to every train_local run (e.g. ``--batch-size 256``)."""

    def __post_init__(self) -> None:
        if not self.modes or len(set(self.modes)) != len(self.modes):
            raise GridError(f"modes must be non-empty and distinct, got {self.modes}")
        if not self.seeds or len(set(self.seeds)) != len(self.seeds) or min(self.seeds) < 0:
            raise GridError(f"seeds must be non-empty, distinct and >= 0, got {self.seeds}")
        if self.epochs < 1:
            raise GridError(f"epochs must be >= 1, got {self.epochs}")
        check_extra_args(self.extra_args)


def check_extra_args(extra_args: Sequence[str]) -> None:
    """Refuse train_local arguments that a grid (or search) sets itself for every run."""
    forbidden = {"--env", "--replay", "--seed", "--epochs", "--out", "--resume",
                 "train.env_id", "replay.mode", "train.seed", "train.epochs"}  # fmt: skip
    clash = sorted({arg.split("=")[0].lstrip("-") for arg in extra_args} & {f.lstrip("-") for f in forbidden})
    if clash:
        raise GridError(f"extra train_local arguments may not set {clash}: the grid sets them")


@dataclass(frozen=True)
class Cell:
    """One run of the grid."""

    mode: str
    seed: int
    folder: Path


def cells(spec: GridSpec, grid_dir: Path) -> list[Cell]:
    """Seed-major order (all modes of seed 0, then seed 1, ...), so an interrupted grid has
    comparable seeds for every mode."""
    return [Cell(mode, seed, grid_dir / mode / f"seed{seed}") for seed in spec.seeds for mode in spec.modes]


def run_state(cell: Cell, epochs: int) -> RunState:
    """See the module docstring."""
    if finished_epochs(cell.folder) >= epochs:
        return RunState.DONE
    if (cell.folder / CHECKPOINT_NAME).is_file():
        return RunState.RESUME
    return RunState.NEW


def train_command(spec: GridSpec, cell: Cell, state: RunState) -> list[str]:
    """The ``python -m pher_learner_node.training.train_local ...`` argv for a cell."""
    command = [sys.executable, "-m", "pher_learner_node.training.train_local",
               "--env", spec.env_id, "--replay", cell.mode, "--seed", str(cell.seed),
               "--epochs", str(spec.epochs), "--out", str(cell.folder), "--no-progress", "--no-plot"]  # fmt: skip
    if state is RunState.RESUME:
        command.append("--resume")
    return command + list(spec.extra_args)


def check_or_write_grid_file(spec: GridSpec, grid_dir: Path) -> None:
    """Record the spec in ``grid.yaml``; on a rerun, refuse other env / extra arguments."""
    path = grid_dir / GRID_FILE
    if path.is_file():
        recorded = yaml.safe_load(path.read_text()) or {}
        if recorded.get("env_id") != spec.env_id:
            raise GridError(f"{path} is a grid of {recorded.get('env_id')!r}, not {spec.env_id!r}")
        if list(recorded.get("extra_args", [])) != list(spec.extra_args):
            raise GridError(
                f"{path} was created with train_local arguments {recorded.get('extra_args')}, "
                f"this command gives {list(spec.extra_args)}; use another --grid-dir"
            )
        modes = list(dict.fromkeys([*recorded.get("modes", []), *spec.modes]))
        seeds = sorted({*recorded.get("seeds", []), *spec.seeds})
        epochs = max(int(recorded.get("epochs", 0)), spec.epochs)
    else:
        modes, seeds, epochs = list(spec.modes), sorted(spec.seeds), spec.epochs
    grid_dir.mkdir(parents=True, exist_ok=True)
    write_grid_file(path, replace(spec, modes=tuple(modes), seeds=tuple(seeds), epochs=epochs))


def write_grid_file(path: Path, spec: GridSpec) -> None:
    """``grid.yaml`` for ``spec`` (env, modes, sorted seeds, epochs, train_local arguments), atomically.

    A grid folder's file lists every mode and seed any command has run there (the union), a results
    folder's only what that command exported: compare.py writes the latter from its own spec."""
    document = {"env_id": spec.env_id, "modes": list(spec.modes), "seeds": sorted(spec.seeds),
                "epochs": spec.epochs, "extra_args": list(spec.extra_args)}  # fmt: skip
    temporary = path.with_name(f".{path.name}.tmp")
    temporary.write_text(yaml.safe_dump(document, sort_keys=False))
    temporary.replace(path)


def train_local_config(arguments: Sequence[str]) -> LearnerConfig:
    """The config that ``train_local`` builds from these arguments (``--out`` not needed)."""
    from pher_learner_node.config import LearnerConfig
    from pher_learner_node.params import unflatten
    from pher_learner_node.training.train_local import build_parser, config_overrides

    args = build_parser().parse_args(["--out", os.devnull, *arguments])
    try:
        return unflatten(LearnerConfig, config_overrides(args))
    except ValueError as error:
        raise GridError(f"train_local arguments {list(arguments)}: {error}") from None


CELL_FIELDS = frozenset({"replay.mode", "train.seed", "train.epochs"})
"""The config fields in which the runs of one grid differ by design."""
IGNORED_FIELDS = CELL_FIELDS | SPEED_ONLY_FIELDS
"""What the new-run check ignores: the cell fields and the speed-only ones (same numbers)."""


def recorded_config(config_text: str) -> dict[str, object]:
    """A run's ``config.yaml`` as a flat config, read through the dataclasses (fields it predates
    take the value older runs had, :func:`pher_learner_node.params.unflatten_recorded`)."""
    from pher_learner_node.config import LearnerConfig
    from pher_learner_node.params import ParameterError, flatten, unflatten_recorded

    flat = flat_config(config_text)
    try:
        return dict(flatten(unflatten_recorded(LearnerConfig, flat)))
    except (ParameterError, ValueError) as error:
        raise GridError(f"recorded config does not load: {error}") from error


def config_differences(
    recorded: Mapping[str, object], wanted: Mapping[str, object], ignore: frozenset[str]
) -> list[str]:
    """The flat config keys, outside ``ignore``, where two configs differ (sorted)."""
    return sorted(
        key for key in set(recorded) | set(wanted) if key not in ignore and recorded.get(key) != wanted.get(key)
    )


def check_new_runs_share_the_config(spec: GridSpec, grid_dir: Path, new_folders: Sequence[Path]) -> None:
    """Refuse to start new runs whose config (the grid's arguments over today's defaults) differs
    from that of a run already in the grid beyond :data:`CELL_FIELDS`: a default changed between
    the two, and the grid would compare runs of two configs. The message names the fields; pinning
    them in the train_local arguments (in a new grid folder) is the way out."""
    if not new_folders:
        return
    from pher_learner_node.params import flatten

    wanted = dict(flatten(train_local_config(["--env", spec.env_id, *spec.extra_args])))
    fresh = {folder.resolve() for folder in new_folders}
    for path in sorted(grid_dir.glob(f"*/seed*/{CONFIG_NAME}")):
        if path.parent.resolve() in fresh:
            continue
        recorded = recorded_config(path.read_text())
        differing = config_differences(recorded, wanted, IGNORED_FIELDS)
        if differing:
            details = ", ".join(f"{key} {recorded.get(key)!r} (a new run: {wanted.get(key)!r})" for key in differing)
            raise GridError(f"{path.parent} was trained with {details}; new runs of this grid would differ "
                            "from it (a default has changed since). Start the grid in another --grid-dir with "
                            "these fields pinned after --, or add only seeds/modes whose config matches")  # fmt: skip


def steps_per_epoch(env_id: str, extra_args: Sequence[str]) -> tuple[int, int]:
    """``(env steps per epoch, warm-up env steps)`` of the config that train_local would build."""
    from pher_sim_node.envs import make_env

    config = train_local_config(["--env", env_id, *extra_args])
    env = make_env(config.train.env_ref)
    try:
        horizon = env.spec.max_episode_steps if env.spec is not None else None
    finally:
        env.close()
    if horizon is None:
        raise GridError(f"{env_id} has no max_episode_steps")
    train = config.train
    return train.cycles_per_epoch * train.episodes_per_cycle * horizon, train.warmup_episodes * horizon


def epochs_for_budget(env_steps: int, per_epoch: int, warmup: int = 0) -> int:
    """The fewest epochs whose env steps reach ``env_steps`` (at least 1)."""
    if per_epoch < 1:
        raise GridError(f"env steps per epoch must be >= 1, got {per_epoch}")
    return max(1, math.ceil((env_steps - warmup) / per_epoch))


Reporter = Callable[[str], None]
StopRule = Callable[[Path], bool]
"""Given a run folder, True when the run may stop before its epoch budget (see :func:`run_jobs`)."""


@dataclass(frozen=True)
class Job:
    """One train_local process to run to completion (or until a stop rule says it is done)."""

    label: str
    """How progress lines name it, e.g. ``"pher seed 0"``."""
    folder: Path
    """The run folder (``--out``); its ``train.log`` gets the process output."""
    command: tuple[str, ...]
    """The full argv."""


JobRunner = Callable[[Sequence[Job], Reporter, StopRule | None], list[Job]]
"""Another executor of jobs, e.g. on a Ray cluster (experiments/ray_runner.py), with run_jobs' contract."""


def run_grid(spec: GridSpec, grid_dir: Path, jobs: int = 1, report: Reporter = print,
             environment: dict[str, str] | None = None, runner: JobRunner | None = None,
             progress_period_s: float = 0.0) -> list[Cell]:  # fmt: skip
    """Bring every cell to ``spec.epochs`` epochs, ``jobs`` train_local processes at a time (or ``runner``'s).

    See :func:`run_jobs` for logs and interruption. With ``progress_period_s > 0`` a progress line
    (:mod:`~pher_learner_node.experiments.grid_progress`) is reported that often. Returns the cells
    that failed (non-zero exit); the others are done.
    """
    if jobs < 1:
        raise GridError(f"jobs must be >= 1, got {jobs}")
    if progress_period_s < 0:
        raise GridError(f"progress_period_s must be >= 0, got {progress_period_s}")
    check_or_write_grid_file(spec, grid_dir)
    pending: list[Job] = []
    by_folder: dict[Path, Cell] = {}
    new_folders: list[Path] = []
    for cell in cells(spec, grid_dir):
        state = run_state(cell, spec.epochs)
        if state is RunState.DONE:
            report(f"[done]   {cell.mode} seed {cell.seed}: {finished_epochs(cell.folder)} epochs")
            continue
        report(f"[{state.value:6}] {cell.mode} seed {cell.seed}: from epoch "
               f"{finished_epochs(cell.folder)} to {spec.epochs}")  # fmt: skip
        pending.append(Job(f"{cell.mode} seed {cell.seed}", cell.folder, tuple(train_command(spec, cell, state))))
        by_folder[cell.folder] = cell
        if state is RunState.NEW:
            new_folders.append(cell.folder)
    check_new_runs_share_the_config(spec, grid_dir, new_folders)
    if runner is not None:
        return [by_folder[job.folder] for job in runner(pending, report, None)]
    progress = (GridProgress({job.folder: (job.label, spec.epochs) for job in pending}, progress_period_s,
                             time.monotonic()) if progress_period_s > 0 and pending else None)  # fmt: skip
    failed = run_jobs(pending, jobs, report, environment, progress=progress)
    return [by_folder[job.folder] for job in failed]


def run_jobs(jobs: Sequence[Job], parallel: int = 1, report: Reporter = print,
             environment: dict[str, str] | None = None, stop: StopRule | None = None,
             poll_s: float = 0.2, progress: GridProgress | None = None) -> list[Job]:  # fmt: skip
    """Run ``jobs`` in order, ``parallel`` processes at a time, from the repository root.

    Each job's output is appended to ``<folder>/train.log``. With ``stop``, a running job whose
    folder satisfies it (checked about once a second) is sent SIGTERM and counts as finished:
    train_local writes its checkpoint atomically after every epoch, so the run keeps every finished
    epoch and can be resumed. On KeyboardInterrupt the running children are terminated the same way
    and the interrupt propagates. With ``progress``, its due lines are reported between polls.
    Returns the jobs that failed (non-zero exit, not stopped by us).
    """
    if parallel < 1:
        raise GridError(f"parallel jobs must be >= 1, got {parallel}")
    env = dict(os.environ if environment is None else environment)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPOSITORY), env.get("PYTHONPATH", "")]))
    pending = list(jobs)
    running: list[tuple[Job, subprocess.Popen[Any], Any, float]] = []
    stopped: set[Path] = set()
    failed: list[Job] = []
    checks = 0
    try:
        while pending or running:
            while pending and len(running) < parallel:
                job = pending.pop(0)
                job.folder.mkdir(parents=True, exist_ok=True)
                log = open(job.folder / LOG_NAME, "a")  # noqa: SIM115 (closed when the child ends)
                log.write(f"\n$ {' '.join(job.command)}\n")
                log.flush()
                child = subprocess.Popen(job.command, cwd=REPOSITORY, env=env, stdout=log, stderr=subprocess.STDOUT)
                running.append((job, child, log, time.monotonic()))
            time.sleep(poll_s)
            checks += 1
            still = []
            for job, child, log, started in running:
                if stop is not None and checks % max(1, round(1.0 / poll_s)) == 0 and job.folder not in stopped \
                        and child.poll() is None and stop(job.folder):  # fmt: skip
                    stopped.add(job.folder)
                    _terminate(child)
                code = child.poll()
                if code is None:
                    still.append((job, child, log, started))
                    continue
                log.close()
                if not report_outcome(job, code, job.folder in stopped, time.monotonic() - started, report):
                    failed.append(job)
            running = still
            if progress is not None and (line := progress.due(time.monotonic(), [r[0].folder for r in running])):
                report(line)
    finally:
        for _job, child, log, _started in running:
            _terminate(child)
            log.close()
    return failed


def report_outcome(job: Job, code: object, stopped: bool, elapsed: float, report: Reporter, via: str = "") -> bool:
    """Report one finished job (stopped by the stop rule, exit 0, or failed); False where it failed."""
    epochs = finished_epochs(job.folder)
    if stopped:
        report(f"[stop]   {job.label}: stop rule met after {epochs} epochs ({elapsed:.0f} s)")
    elif code == 0:
        report(f"[ok]     {job.label}: {epochs} epochs ({elapsed:.0f} s{via})")
    else:
        report(f"[FAILED] {job.label}: exit {code}, see {job.folder / LOG_NAME}")
        return False
    return True


def split_passthrough(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """``[script args] -- [train_local args]`` (the scripts' command-line convention)."""
    items = list(argv)
    if "--" in items:
        cut = items.index("--")
        return items[:cut], items[cut + 1 :]
    return items, []


def interrupt_on_sigterm() -> None:
    """Make SIGTERM raise KeyboardInterrupt, so a script stops its runs as on Ctrl-C."""

    def _interrupt(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    signal.signal(signal.SIGTERM, _interrupt)


def relative_to_repository(path: Path) -> str:
    """``path`` relative to the checkout when it is inside it (for printed commands), else as given."""
    try:
        return str(path.resolve().relative_to(REPOSITORY))
    except ValueError:
        return str(path)


def _terminate(child: subprocess.Popen[Any]) -> None:
    """SIGTERM, then SIGKILL after 30 s."""
    if child.poll() is not None:
        return
    child.terminate()
    try:
        child.wait(timeout=30)
    except subprocess.TimeoutExpired:
        child.kill()
        child.wait()
