"""ROS-free core of ``scripts/evaluate.py``: tally complete episodes from step records, summarize them.

An episode counts only if its records were seen from step 0 to the record that closes it
(``terminated`` or ``truncated``) with no gap: one seen from the middle (it began before the monitor
matched the sim) is skipped, so every counted episode is a whole, deterministic episode. Each sim
contributes its first ``quota[sim]`` complete episodes (the quotas split N over the sims), so a run
with fixed seeds always counts the same episodes.

Summary of n counted episodes with s successes (final ``is_success``):

    success_rate p̂ = s / n
    95 % Wilson score interval: (p̂ + z²/2n ± z sqrt(p̂(1-p̂)/n + z²/4n²)) / (1 + z²/n),  z = 1.96
    mean return = mean over episodes of Σ_t r_t;  mean length = mean number of steps
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

Z_95 = 1.959963984540054


def wilson_interval(successes: int, trials: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (see the module docstring); (0, 1) if no trials."""
    if trials <= 0:
        return (0.0, 1.0)
    p = successes / trials
    denominator = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denominator
    low = 0.0 if successes == 0 else max(0.0, centre - half)  # exact at the ends (no 0.9999999999999999)
    high = 1.0 if successes == trials else min(1.0, centre + half)
    return (low, high)


def split_quota(episodes: int, sim_ids: list[str]) -> dict[str, int]:
    """``episodes`` spread over the sims, the first ones getting one more when it does not divide."""
    if episodes < 1 or not sim_ids:
        raise ValueError(f"need >= 1 episode and >= 1 sim, got {episodes} and {sim_ids}")
    base, extra = divmod(episodes, len(sim_ids))
    return {sim_id: base + (1 if i < extra else 0) for i, sim_id in enumerate(sim_ids)}


@dataclass(frozen=True)
class EpisodeResult:
    sim_id: str
    episode: int
    success: bool
    episode_return: float
    length: int


@dataclass
class _Open:
    episode: int
    next_step: int
    episode_return: float = 0.0


@dataclass
class EpisodeTally:
    """Counts complete episodes per sim up to each sim's quota."""

    quota: dict[str, int]
    results: list[EpisodeResult] = field(default_factory=list)
    skipped: int = 0
    """Episodes seen only in part (gap, or first seen after step 0)."""
    _open: dict[str, _Open] = field(default_factory=dict)

    def add(
        self, sim_id: str, episode: int, step: int, reward: float, done: bool, is_success: bool
    ) -> EpisodeResult | None:
        """Feed one step record; returns the episode it completed, if it completed a counted one."""
        if self.counted(sim_id) >= self.quota.get(sim_id, 0):
            return None
        current = self._open.get(sim_id)
        if step == 0:
            if current is not None and current.episode == episode and current.next_step == 1:
                return None  # a republished step 0
            if current is not None and current.next_step > 0 and current.episode != episode:
                self.skipped += 1  # the previous one never closed
            self._open[sim_id] = _Open(episode, 1)
            return None
        if current is None or current.episode != episode:
            return None  # an episode seen from its middle: not counted
        if step == current.next_step - 1:
            return None  # a republished record
        if step != current.next_step:
            self.skipped += 1
            del self._open[sim_id]
            return None
        current.episode_return += reward
        current.next_step += 1
        if not done:
            return None
        del self._open[sim_id]
        result = EpisodeResult(sim_id, episode, bool(is_success), current.episode_return, step)
        self.results.append(result)
        return result

    def counted(self, sim_id: str) -> int:
        return sum(1 for r in self.results if r.sim_id == sim_id)

    @property
    def complete(self) -> bool:
        return all(self.counted(sim_id) >= n for sim_id, n in self.quota.items())

    def summary(self) -> dict[str, Any]:
        """``success_rate``, its 95 % interval, mean return and length, and every episode."""
        results = sorted(self.results, key=lambda r: (r.sim_id, r.episode))
        n = len(results)
        successes = sum(r.success for r in results)
        low, high = wilson_interval(successes, n)
        return {
            "episodes": n,
            "successes": successes,
            "success_rate": successes / n if n else math.nan,
            "success_rate_95": [low, high],
            "mean_return": sum(r.episode_return for r in results) / n if n else math.nan,
            "mean_episode_length": sum(r.length for r in results) / n if n else math.nan,
            "skipped_partial_episodes": self.skipped,
            "per_episode": [asdict(r) for r in results],
        }
