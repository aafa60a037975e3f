"""A config search: which training config reaches a test-success target in the fewest env steps,
and which gets there fastest in wall-clock.

Each *candidate* is a named set of train_local arguments (width, batch, envs, updates per cycle).
Every candidate x seed is one train_local run folder, trained until its test success first reaches
``target`` (then it is stopped: the point is the time to the target, not the plateau) or until
``max_epochs``. Layout::

    SEARCH_DIR/search.yaml               env, mode, target, max_epochs, common and per-candidate args
    SEARCH_DIR/<candidate>/seed<k>/      a train_local run folder

It reuses :mod:`grid`'s resumable runs: a stopped or interrupted run resumes bit-for-bit from its
last epoch checkpoint, a run that has reached the target (or the budget) is not run again, and a
candidate name is bound to its arguments when first recorded (rerunning with other arguments for
the same name raises :class:`~pher_learner_node.experiments.grid.GridError`).

What is measured, per run: the env steps and the training wall seconds (``wall_s``, which counts
collection, updates and test rollouts) at the end of the first epoch whose test success is
``>= target``, as in :func:`~pher_learner_node.experiments.aggregate.first_crossing`. Per
candidate, the medians over seeds, +inf ("never") when the median seed did not get there.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from pher_learner_node.config import SPEED_ONLY_FIELDS
from pher_learner_node.experiments.aggregate import RunCurve, first_crossing, read_run_csv
from pher_learner_node.experiments.grid import (
    Cell,
    GridError,
    GridSpec,
    Job,
    JobRunner,
    Reporter,
    RunState,
    check_extra_args,
    config_differences,
    recorded_config,
    run_jobs,
    train_local_config,
)
from pher_learner_node.experiments.grid import train_command as grid_train_command
from pher_learner_node.run_folder import CHECKPOINT_NAME, CONFIG_NAME, PROGRESS_NAME, finished_epochs

SEARCH_FILE = "search.yaml"
_NAME = re.compile(r"^[a-z0-9][a-z0-9_.-]*$")


@dataclass(frozen=True)
class Candidate:
    """One config of the search."""

    name: str
    """Folder-safe name (lower case, digits, ``_.-``)."""
    args: tuple[str, ...]
    """train_local arguments on top of the common ones (empty: the defaults)."""

    def __post_init__(self) -> None:
        if not _NAME.match(self.name):
            raise GridError(f"candidate name {self.name!r} must match {_NAME.pattern}")
        check_extra_args(self.args)


@dataclass(frozen=True)
class SearchSpec:
    """The search: one env and replay mode, the seeds, the target and the epoch cap."""

    env_id: str
    mode: str
    seeds: tuple[int, ...]
    target: float
    """Test success at which a run stops, in (0, 1]."""
    max_epochs: int
    """A run that has not reached ``target`` stops here."""
    candidates: tuple[Candidate, ...]
    common_args: tuple[str, ...] = ()
    """Given to every run before the candidate's own arguments (e.g. ``--torch-threads 1``)."""

    def __post_init__(self) -> None:
        if not 0.0 < self.target <= 1.0:
            raise GridError(f"target must be in (0, 1], got {self.target}")
        names = [candidate.name for candidate in self.candidates]
        if not names or len(set(names)) != len(names):
            raise GridError(f"candidates must be non-empty with distinct names, got {names}")
        for candidate in self.candidates:
            self.grid_spec(candidate)  # validates seeds, the cap and the common arguments

    def grid_spec(self, candidate: Candidate) -> GridSpec:
        """The one-mode grid that a candidate's runs are cells of (train_local gets the common
        arguments, then the candidate's)."""
        return GridSpec(self.env_id, (self.mode,), self.seeds, self.max_epochs, (*self.common_args, *candidate.args))


def run_folder(search_dir: Path, candidate: Candidate, seed: int) -> Path:
    return search_dir / candidate.name / f"seed{seed}"


def reached(folder: Path, target: float) -> bool:
    """Whether the run's ``progress.csv`` has an epoch with test success ``>= target``."""
    if not (folder / PROGRESS_NAME).is_file():
        return False
    curve = read_run_csv(folder / PROGRESS_NAME, folder.parent.name, 0)
    return bool(np.any(curve.test_success >= target))


def train_command(spec: SearchSpec, candidate: Candidate, seed: int, folder: Path) -> tuple[str, ...]:
    """The train_local argv (:func:`grid.train_command`); ``--resume`` when the folder has a checkpoint."""
    state = RunState.RESUME if (folder / CHECKPOINT_NAME).is_file() else RunState.NEW
    return tuple(grid_train_command(spec.grid_spec(candidate), Cell(spec.mode, seed, folder), state))


def check_or_write_search_file(spec: SearchSpec, search_dir: Path) -> None:
    """Record the spec in ``search.yaml``; on a rerun, refuse another env, mode, target or common
    arguments, or other arguments under a recorded candidate name (new candidates are added)."""
    path = search_dir / SEARCH_FILE
    recorded: dict[str, object] = {}
    if path.is_file():
        recorded = yaml.safe_load(path.read_text()) or {}
        for key, value in (("env_id", spec.env_id), ("mode", spec.mode), ("target", spec.target),
                           ("common_args", list(spec.common_args))):  # fmt: skip
            if recorded.get(key) != value:
                raise GridError(f"{path} has {key} {recorded.get(key)!r}, this command gives {value!r}; "
                                "use another --search-dir")  # fmt: skip
    known = dict(recorded.get("candidates", {}) or {})  # type: ignore[call-overload]
    for candidate in spec.candidates:
        if candidate.name in known and list(known[candidate.name]) != list(candidate.args):
            raise GridError(f"{path}: candidate {candidate.name!r} was recorded with {known[candidate.name]}, "
                            f"this command gives {list(candidate.args)}")  # fmt: skip
        known[candidate.name] = list(candidate.args)
    seeds = sorted({*(recorded.get("seeds", []) or []), *spec.seeds})  # type: ignore[misc]
    document = {"env_id": spec.env_id, "mode": spec.mode, "target": spec.target,
                "max_epochs": max(int(recorded.get("max_epochs", 0) or 0), spec.max_epochs),  # type: ignore[call-overload]
                "seeds": seeds, "common_args": list(spec.common_args), "candidates": known}  # fmt: skip
    search_dir.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{SEARCH_FILE}.tmp")
    temporary.write_text(yaml.safe_dump(document, sort_keys=False))
    temporary.replace(path)


def candidate_config(spec: SearchSpec, candidate: Candidate, seed: int) -> dict[str, object]:
    """The flat config (``{"replay.alpha": 0.6, ...}``) that train_local builds for this run."""
    from pher_learner_node.params import flatten

    arguments = ["--env", spec.env_id, "--replay", spec.mode, "--seed", str(seed),
                 "--epochs", str(spec.max_epochs), *spec.common_args, *candidate.args]  # fmt: skip
    return dict(flatten(train_local_config(arguments)))


def reuse_run(spec: SearchSpec, candidate: Candidate, seed: int, source: Path, search_dir: Path) -> Path:
    """Take an existing run folder (e.g. a compare.py grid run) as this candidate's seed.

    Its ``config.yaml`` (read through the config dataclasses, so fields added since it was written
    take their defaults) must equal the candidate's config except for ``train.epochs``; its
    ``progress.csv`` is copied up to the first epoch at the target (all of it if never), so every
    search run ends where the search would have stopped it. No checkpoint is copied: a reused run
    that never reached the target is not continued. Refuses to overwrite an existing run.
    """
    destination = run_folder(search_dir, candidate, seed)
    if (destination / PROGRESS_NAME).exists():
        raise GridError(f"{destination} already has a run; not overwriting it with {source}")
    try:
        config_text = (source / CONFIG_NAME).read_text()
        lines = (source / PROGRESS_NAME).read_text().splitlines(keepends=True)
    except OSError as error:
        raise GridError(f"cannot reuse {source}: {error}") from error
    recorded = recorded_config(config_text)
    wanted = candidate_config(spec, candidate, seed)
    differing = config_differences(recorded, wanted, frozenset({"train.epochs"}) | SPEED_ONLY_FIELDS)
    if differing:
        details = ", ".join(f"{key}: {recorded.get(key)!r} != {wanted.get(key)!r}" for key in differing)
        raise GridError(f"{source} is not a run of candidate {candidate.name!r} seed {seed}: {details}")
    curve = read_run_csv(source / PROGRESS_NAME, candidate.name, seed)
    hits = np.flatnonzero(curve.test_success >= spec.target)
    keep = int(hits[0]) + 1 if hits.size else len(curve)
    destination.mkdir(parents=True, exist_ok=True)
    (destination / CONFIG_NAME).write_text(config_text)
    (destination / PROGRESS_NAME).write_text("".join(lines[: keep + 1]))
    return destination


def pending_jobs(spec: SearchSpec, search_dir: Path, report: Reporter = print) -> list[Job]:
    """The runs still to train, seed-major (every candidate's seed 0 first)."""
    jobs = []
    for seed in spec.seeds:
        for candidate in spec.candidates:
            folder = run_folder(search_dir, candidate, seed)
            epochs = finished_epochs(folder)
            label = f"{candidate.name} seed {seed}"
            if reached(folder, spec.target):
                report(f"[done]   {label}: reached {spec.target:g} within {epochs} epochs")
            elif epochs >= spec.max_epochs:
                report(f"[done]   {label}: {epochs} epochs without reaching {spec.target:g}")
            else:
                report(f"[run]    {label}: from epoch {epochs} (cap {spec.max_epochs})")
                jobs.append(Job(label, folder, train_command(spec, candidate, seed, folder)))
    return jobs


def run_search(
    spec: SearchSpec, search_dir: Path, jobs: int = 1, report: Reporter = print, runner: JobRunner | None = None
) -> list[Job]:
    """Train every pending run (``jobs`` at a time, or on ``runner``), stopping each at the target; returns failures."""
    check_or_write_search_file(spec, search_dir)
    pending = pending_jobs(spec, search_dir, report)
    if runner is not None:
        return runner(pending, report, lambda f: reached(f, spec.target))
    return run_jobs(pending, jobs, report, stop=lambda f: reached(f, spec.target))


@dataclass(frozen=True)
class CandidateResult:
    """One row of the search table."""

    name: str
    seeds: int
    reached: int
    """Seeds that reached the target."""
    env_steps: tuple[float, ...]
    """Per seed: env steps at the first epoch at the target (+inf: never, within its epochs)."""
    wall_s: tuple[float, ...]
    """Per seed: training wall seconds at that epoch (+inf: never; NaN: the CSV has no wall_s)."""
    seconds_per_epoch: float
    """Median over seeds of the mean wall seconds per epoch."""
    epochs_run: int
    """Most epochs any seed ran."""

    @property
    def median_env_steps(self) -> float:
        return float(np.median(self.env_steps))

    @property
    def median_wall_s(self) -> float:
        return float(np.median(self.wall_s))


def summarize_candidate(name: str, curves: Sequence[RunCurve], target: float) -> CandidateResult:
    """Per-seed first crossings of ``target`` over each run's whole curve (runs may differ in
    length: each stops at its own target)."""
    if not curves:
        raise GridError(f"candidate {name!r} has no runs with a finished epoch")
    steps = tuple(first_crossing(c.env_steps, c.test_success, target) for c in curves)
    walls = tuple(math.nan if c.wall_s is None else first_crossing(c.wall_s, c.test_success, target)
                  for c in curves)  # fmt: skip
    per_epoch = [float(c.wall_s[-1] / len(c)) for c in curves if c.wall_s is not None]
    return CandidateResult(name, len(curves), sum(math.isfinite(s) for s in steps), steps, walls,
                           float(np.median(per_epoch)) if per_epoch else math.nan,
                           max(len(c) for c in curves))  # fmt: skip


def _format(value: float, scale: float = 1.0, digits: int = 0) -> str:
    if math.isnan(value):
        return "-"
    return f"{value / scale:,.{digits}f}" if math.isfinite(value) else "never"


def format_search_table(results: Sequence[CandidateResult], args: Mapping[str, Sequence[str]], target: float) -> str:
    """Markdown: one row per candidate, sorted by median env steps to the target."""
    header = ["config", "train_local arguments", "seeds reaching", f"median env steps to {target:g}",
              "per seed", f"median wall min to {target:g}", "per seed (min)", "s per epoch"]  # fmt: skip
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for result in sorted(results, key=lambda r: (r.median_env_steps, r.median_wall_s)):
        arguments = " ".join(args.get(result.name, ())) or "(defaults)"
        cells = [result.name, f"`{arguments}`", f"{result.reached}/{result.seeds}",
                 _format(result.median_env_steps), " / ".join(_format(s, 1e3) + "k" if math.isfinite(s)
                                                              else "never" for s in result.env_steps),
                 _format(result.median_wall_s, 60.0, 1), " / ".join(_format(w, 60.0, 1) for w in result.wall_s),
                 _format(result.seconds_per_epoch, 1.0, 1)]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def best(results: Sequence[CandidateResult]) -> tuple[CandidateResult | None, CandidateResult | None]:
    """(fewest median env steps, least median wall seconds) among candidates whose median seed
    reached the target; None when none did."""
    finite = [r for r in results if math.isfinite(r.median_env_steps)]
    if not finite:
        return None, None
    by_steps = min(finite, key=lambda r: (r.median_env_steps, r.median_wall_s))
    by_wall = min(finite, key=lambda r: (r.median_wall_s, r.median_env_steps))
    return by_steps, by_wall
