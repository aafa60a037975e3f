"""The simulator's parameters: :class:`SimConfig` and its modes (mirrored 1:1 by the sim node's ROS parameters).

See :mod:`pher_sim_node.core` for what each mode and timeout policy does, and docs/sim_node.md for the
parameter table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from pher_msgs_py.topics import check_sim_id
from pher_sim_node import envs


class Mode(Enum):
    """How the sim advances."""

    LOCKSTEP = "lockstep"
    """One env step per valid command for the current (episode, step). The default, for learning."""
    FREE_RUNNING = "free_running"
    """One env step per tick at ``rate_hz``, holding the last accepted action. For real-time demos."""


class TimeoutPolicy(Enum):
    """What the lockstep sim does after ``step_timeout_s`` without a valid command."""

    REPUBLISH = "republish"
    """Re-send the current record, forever: a vanished client leaves the sim waiting (the default)."""
    TRUNCATE = "truncate"
    """Re-send it ``max_timeout_republish`` times, then close the episode with a timeout record."""


@dataclass(frozen=True)
class SimConfig:
    """Parameters of one simulator instance (mirrored 1:1 by the node's ROS parameters)."""

    env_id: str
    """A registered gymnasium goal env id, or ``MODULE:ID`` (see :mod:`pher_sim_node.envs`); stored bare."""
    sim_id: str = ""
    """Namespace token ``/pher/<sim_id>``; empty derives it from env_id (``FetchPush-v4`` → ``fetch_push_0``)."""
    seed: int = 0
    """Seed of the first reset; later resets continue the env's RNG."""
    mode: Mode = Mode.LOCKSTEP
    """Lockstep (default) or free-running."""
    step_timeout_s: float = 1.0
    """Lockstep: seconds without a valid command before the timeout policy acts; 0 disables timeouts."""
    timeout_policy: TimeoutPolicy = TimeoutPolicy.REPUBLISH
    """What a timeout does (see :class:`TimeoutPolicy`)."""
    max_timeout_republish: int = 10
    """TRUNCATE: republishes of one step before the episode is closed as truncated."""
    max_episode_steps: int = 0
    """Time limit of an episode; 0 keeps the env's registered limit."""
    rate_hz: float = 25.0
    """Free-running: steps per second (25 Hz = real time for dt = 0.04 s)."""
    render_size: tuple[int, int] | None = None
    """``(width, height)`` of offscreen camera images; None disables rendering."""
    first_episode: int = 0
    """Id of the first episode (a respawned sim starts at a fresh range, so episode ids never repeat)."""
    batch: str = ""
    """The batch process stepping this env (announced in the spec, :mod:`pher_msgs_py.batch`); "" for a sim of its own."""
    env_module: str = ""
    """A module imported before ``gym.make`` so that it registers ``env_id`` (or the ``MODULE:`` of env_id)."""

    @property
    def env_ref(self) -> envs.EnvRef:
        """The env id and its module, as :func:`pher_sim_node.envs.make_env` takes them."""
        return envs.EnvRef(self.env_id, self.env_module)

    @property
    def timeout_summary(self) -> str:
        """The step timeout for the start-up log: ``timeout 1.0s republish``, or ``no step timeout`` (0)."""
        if self.step_timeout_s == 0:
            return "no step timeout"
        return f"timeout {self.step_timeout_s}s {self.timeout_policy.value}"

    def __post_init__(self) -> None:
        ref = envs.check_env_id(self.env_id, self.env_module)
        object.__setattr__(self, "env_id", ref.env_id)
        object.__setattr__(self, "env_module", ref.module)
        if not self.sim_id:
            object.__setattr__(self, "sim_id", envs.default_sim_id(self.env_id))
        check_sim_id(self.sim_id)
        if self.batch:
            check_sim_id(self.batch)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed < 2**32:
            raise ValueError(f"SimConfig.seed must be an int in [0, 2**32), got {self.seed!r}")
        if not (math.isfinite(self.step_timeout_s) and self.step_timeout_s >= 0):
            raise ValueError(f"SimConfig.step_timeout_s must be >= 0, got {self.step_timeout_s!r}")
        if self.max_timeout_republish < 0:
            raise ValueError(f"SimConfig.max_timeout_republish must be >= 0, got {self.max_timeout_republish}")
        if self.max_episode_steps < 0:
            raise ValueError(
                f"SimConfig.max_episode_steps must be >= 0 (0 = env default), got {self.max_episode_steps}"
            )
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"SimConfig.rate_hz must be > 0, got {self.rate_hz!r}")
        if isinstance(self.first_episode, bool) or not 0 <= self.first_episode < 2**53:
            raise ValueError(f"SimConfig.first_episode must be an int in [0, 2**53), got {self.first_episode!r}")
        if self.render_size is not None and (min(self.render_size) < 1 or len(self.render_size) != 2):
            raise ValueError(f"SimConfig.render_size must be (width, height) >= 1, got {self.render_size}")
