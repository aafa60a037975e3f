"""A long grid's progress: one line every period, with the epochs done, the rate and the time left.

A grid of six 1M-step runs takes many hours, and its runs print nothing to the grid's terminal
(``train_local --no-progress``; their output goes to each run's ``train.log``). So ``run_jobs`` asks a
:class:`GridProgress` after every poll whether a line is due, and prints it: ::

    [progress] 124/600 epochs (20.7 %); 1.9 epochs/min over 1 h 05 min; about 4 h 10 min left;
    running: uniform seed 0 21/100, pher seed 0 20/100

The counts come from the runs' own ``progress.csv`` rows (``run_folder.finished_epochs``), so epochs done
before this invocation count as done, and the rate is that of this invocation only:

    rate = (E_now - E_start) / (t_now - t_start),      time left = (E_target - E_now) / rate,

over every job of the grid (``E``: epochs summed over its runs). With no epoch finished yet in this
invocation the line says so instead of guessing.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from pher_learner_node.run_folder import finished_epochs


def duration_text(seconds: float) -> str:
    """``40 s``, ``12 min``, ``1 h 05 min`` (rounded down to the unit shown)."""
    seconds = max(0.0, seconds)
    if seconds < 60:
        return f"{seconds:.0f} s"
    minutes = int(seconds // 60)
    if minutes < 60:
        return f"{minutes} min"
    return f"{minutes // 60} h {minutes % 60:02d} min"


@dataclass
class GridProgress:
    """Tracks a grid's runs; :meth:`due` returns a progress line once every ``period_s`` seconds."""

    targets: Mapping[Path, tuple[str, int]]
    """Run folder -> (label, the epochs it must reach)."""
    period_s: float
    started_s: float
    """Monotonic time of the first observation."""
    start_epochs: int = field(init=False)
    last_line_s: float = field(init=False)

    def __post_init__(self) -> None:
        if not self.period_s > 0:
            raise ValueError(f"period_s must be > 0, got {self.period_s}")
        self.start_epochs = self.done()
        self.last_line_s = self.started_s

    def done(self) -> int:
        """Epochs finished over every run, each counted up to its target."""
        return sum(min(finished_epochs(folder), target) for folder, (_, target) in self.targets.items())

    def line(self, now_s: float, running: Sequence[Path] = ()) -> str:
        """The progress line at ``now_s`` (module docstring), naming the ``running`` run folders."""
        total = sum(target for _, target in self.targets.values())
        done = self.done()
        elapsed = now_s - self.started_s
        share = 100.0 * done / total if total else 100.0
        parts = [f"[progress] {done}/{total} epochs ({share:.1f} %)"]
        gained = done - self.start_epochs
        if gained > 0 and elapsed > 0:
            rate = gained / elapsed
            parts.append(f"{60.0 * rate:.2g} epochs/min over {duration_text(elapsed)}")
            parts.append(f"about {duration_text((total - done) / rate)} left")
        else:
            parts.append(f"no epoch finished in the {duration_text(elapsed)} since this command started")
        named = [f"{self.targets[folder][0]} {finished_epochs(folder)}/{self.targets[folder][1]}"
                 for folder in running if folder in self.targets]  # fmt: skip
        if named:
            parts.append("running: " + ", ".join(named))
        return "; ".join(parts)

    def due(self, now_s: float, running: Sequence[Path] = ()) -> str | None:
        """The line if ``period_s`` has passed since the last one (or the start), else None."""
        if now_s - self.last_line_s < self.period_s:
            return None
        self.last_line_s = now_s
        return self.line(now_s, running)
