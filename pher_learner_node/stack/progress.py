"""Live progress of a run from the learner's stats: a tqdm bar over epochs (ROS-free; fed by the CLI).

The bar's position is the epoch (evaluated epochs, as in the CSV); its postfix shows env steps,
updates, the last test success, env steps/s (over the last few seconds), buffer fill, dropped
episodes, the sims' env failures and respawns.
"""

from __future__ import annotations

import math
import time
from collections import deque
from typing import Any

from pher_msgs_py import LearnerStats, PolicyStats


class Progress:
    """Turns stats into a bar; ``update`` is cheap, call it for every stats message."""

    def __init__(self, epochs: int, description: str, enabled: bool = True) -> None:
        from tqdm import tqdm

        self.epochs = epochs
        self.bar: Any = tqdm(total=epochs, desc=description, unit="epoch", disable=not enabled, dynamic_ncols=True)
        self.last: LearnerStats | None = None
        self.policy: PolicyStats | None = None
        self.respawns = 0
        self.env_failures = 0
        """The sims' env failures so far (each abandoned an episode; set by the monitor)."""
        self._samples: deque[tuple[float, int]] = deque(maxlen=20)

    def steps_per_s(self) -> float:
        if len(self._samples) < 2:
            return math.nan
        (t0, s0), (t1, s1) = self._samples[0], self._samples[-1]
        return (s1 - s0) / (t1 - t0) if t1 > t0 else math.nan

    def update(self, stats: LearnerStats, now: float | None = None) -> None:
        self._samples.append((time.monotonic() if now is None else now, stats.env_steps))
        self.last = stats
        if stats.epoch > self.bar.n:
            self.bar.update(stats.epoch - self.bar.n)
        self.bar.set_postfix_str(self.postfix(), refresh=True)

    def postfix(self) -> str:
        stats = self.last
        if stats is None:
            return "waiting for the learner"
        success = "-" if math.isnan(stats.test_success) else f"{stats.test_success:.2f}"
        parts = [
            f"steps {stats.env_steps}",
            f"updates {stats.updates}",
            f"success {success}",
            f"{self.steps_per_s():.0f} steps/s",
            f"buffer {stats.buffer_fill:.1%}",
        ]
        if stats.dropped_episodes:
            parts.append(f"dropped {stats.dropped_episodes}")
        if self.env_failures:
            parts.append(f"env failures {self.env_failures}")
        if self.respawns:
            parts.append(f"respawns {self.respawns}")
        if self.policy is not None and not math.isnan(self.policy.latency_mean_ms):
            parts.append(f"policy {self.policy.latency_mean_ms:.2f} ms")
        return ", ".join(parts)

    def write(self, text: str) -> None:
        self.bar.write(text)

    def close(self) -> None:
        self.bar.close()
