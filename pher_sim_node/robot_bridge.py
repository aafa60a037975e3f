"""The robot bridge's ROS-free core: the sim side of the contract for a real robot, free-running at a fixed rate.

:class:`BridgeCore` drives a :class:`~pher_sim_node.robot.Robot` and produces the step records a sim would;
the node (:mod:`pher_sim_node.robot_bridge_node`) only converts messages and calls it with the time
(``now_s``, monotonic seconds), so every rule below is tested without DDS.

Ticks. The node calls :meth:`BridgeCore.tick` every ``1 / rate_hz`` s. A tick of episode ``e`` at step ``k``:

1. picks the action (below) and, unless the e-stop is engaged or there is none, calls ``robot.apply(action)``;
2. reads ``robot.observe()``, ``robot.achieved_goal()`` and yields record ``(e, k+1)`` whose ``action`` is what
   was applied (zeros when nothing was), ``reward = robot.compute_reward(ag, g)``, ``is_success`` likewise;
3. at ``k + 1 = max_episode_steps`` that record is truncated (closes the episode), and the next tick resets
   the robot (``robot.reset``, ``robot.next_goal``) and yields ``(e+1, 0)``, unless the e-stop is engaged:
   then the reset waits until it is cleared (a reset moves the robot).

Commands (``(ce, ck, a)``, answers to record ``(ce, ck)``), checked in this order:

1. wrong size → ``WRONG_SIZE``, NaN/inf → ``NON_FINITE``: never held;
2. e-stop engaged → ``ESTOPPED``: dropped, not held (counted);
3. address as in the sim's free-running mode: held if ``ce == e`` and ``last held step < ck <= k``;
   ``ck`` equal to the last held step → ``DUPLICATE``, before → ``STALE``, after → ``EARLY``;
4. **clipped** to ``[action_low, action_high]`` (``CLIPPED``, counted) and held: each later tick applies it.

Which action a tick applies:

- none (``robot.apply`` not called) from each episode start and each e-stop clear until a command is held:
  a robot that was never commanded (or was stopped) is not moved by a default;
- the held command while it is fresh: younger than ``command_timeout_s`` (0: never stale);
- after the timeout (no new command held for ``command_timeout_s`` since the last one): :class:`TimeoutAction`
  ``HOLD`` applies the held command again, ``ZERO`` applies zeros; the first stale tick counts one ``timeouts``, every stale tick
  ``timeout_ticks``; a new command ends it.

E-stop (:meth:`set_estop`): while engaged, no tick calls ``robot.apply`` and every command is dropped; records go
on (action zeros: nothing applied) so tools and the policy see the robot's state. Engaging forgets the held
command, so clearing does not resume a command given before the stop.

Statistics (:class:`BridgeStatistics`, on ``/diagnostics``): the tick interval (mean, min, max over the last
diagnostics window; ``overruns``: intervals above ``OVERRUN_FACTOR`` periods) and the command latency (from the
tick that produced record ``(e, ck)`` to the arrival of its command).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from pher_msgs_py import EnvSpec, StepRecord, Violation
from pher_msgs_py.labelled import FloatArray
from pher_msgs_py.topics import check_sim_id
from pher_sim_node.robot import Robot, checked_vector

OVERRUN_FACTOR = 1.5
"""A tick interval longer than this many periods counts as an overrun."""


class TimeoutAction(Enum):
    """What a tick applies once the held command is older than ``command_timeout_s``."""

    HOLD = "hold"
    """The last held (clipped) command, again: for actions that are targets (a position to stay at)."""
    ZERO = "zero"
    """Zeros: for actions that are rates or displacements (Fetch's ``dx, dy, dz``), where zero means stop."""


class CommandResult(Enum):
    """How :meth:`BridgeCore.on_command` classified a command."""

    HELD = "held"
    CLIPPED = "clipped"
    """Held, after clipping to the spec's bounds."""
    ESTOPPED = "estopped"
    DUPLICATE = "duplicate"
    STALE = "stale"
    EARLY = "early"
    WRONG_SIZE = "wrong_size"
    NON_FINITE = "non_finite"
    MALFORMED = "malformed"
    """Not a JointCommand: labels, layout or ids (the node's decoder, :meth:`BridgeCore.count_malformed`)."""


ACCEPTED = frozenset({CommandResult.HELD, CommandResult.CLIPPED})


@dataclass(frozen=True)
class BridgeConfig:
    """The bridge's parameters (mirrored 1:1 by the node's ROS parameters)."""

    sim_id: str
    """Namespace token: the bridge speaks on ``/pher/<sim_id>/``."""
    rate_hz: float = 25.0
    """Control rate: ticks per second (the spec's ``dt`` is ``1 / rate_hz``)."""
    command_timeout_s: float = 0.5
    """A held command older than this is stale (:class:`TimeoutAction`); 0 = never."""
    timeout_action: TimeoutAction = TimeoutAction.ZERO
    seed: int = 0
    """Passed to the first ``robot.reset``; announced in the spec."""
    first_episode: int = 0
    start_estopped: bool = False
    """Start with the e-stop engaged (cleared by a ``False`` on the e-stop topic)."""

    def __post_init__(self) -> None:
        check_sim_id(self.sim_id)
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"rate_hz must be > 0, got {self.rate_hz}")
        if not (math.isfinite(self.command_timeout_s) and self.command_timeout_s >= 0):
            raise ValueError(f"command_timeout_s must be >= 0 (0: never), got {self.command_timeout_s}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed < 2**32:
            raise ValueError(f"seed must be an int in [0, 2**32), got {self.seed!r}")
        if isinstance(self.first_episode, bool) or not isinstance(self.first_episode, int) or self.first_episode < 0:
            raise ValueError(f"first_episode must be an int >= 0, got {self.first_episode!r}")

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


@dataclass
class RunningStatistics:
    """Count, mean, minimum and maximum of the values added since the last :meth:`clear`."""

    count: int = 0
    total: float = 0.0
    minimum: float = math.inf
    maximum: float = -math.inf

    def add(self, value: float) -> None:
        self.count += 1
        self.total += value
        self.minimum = min(self.minimum, value)
        self.maximum = max(self.maximum, value)

    @property
    def mean(self) -> float:
        return self.total / self.count if self.count else math.nan

    def clear(self) -> None:
        self.count, self.total, self.minimum, self.maximum = 0, 0.0, math.inf, -math.inf


@dataclass
class BridgeStatistics:
    """Counters since the start, and the tick and latency statistics of the current diagnostics window."""

    ticks: int = 0
    actions_applied: int = 0
    """Calls of ``robot.apply``."""
    episodes: int = 0
    commands: dict[CommandResult, int] = field(default_factory=lambda: dict.fromkeys(CommandResult, 0))
    timeouts: int = 0
    timeout_ticks: int = 0
    estop_engagements: int = 0
    estopped_ticks: int = 0
    overruns: int = 0
    tick_interval_s: RunningStatistics = field(default_factory=RunningStatistics)
    command_latency_s: RunningStatistics = field(default_factory=RunningStatistics)

    def values(self) -> dict[str, float]:
        """Every counter and window statistic by name (the node's diagnostics key-values)."""
        values: dict[str, float] = {
            "ticks": self.ticks,
            "actions_applied": self.actions_applied,
            "episodes_started": self.episodes,
            "timeouts": self.timeouts,
            "timeout_ticks": self.timeout_ticks,
            "estop_engagements": self.estop_engagements,
            "estopped_ticks": self.estopped_ticks,
            "overruns": self.overruns,
        }
        values.update({f"commands_{result.value}": count for result, count in self.commands.items()})
        for name, stats in (("tick_interval_s", self.tick_interval_s), ("command_latency_s", self.command_latency_s)):
            values[f"{name}_mean"] = stats.mean
            values[f"{name}_min"] = stats.minimum if stats.count else math.nan
            values[f"{name}_max"] = stats.maximum if stats.count else math.nan
        values["rate_hz"] = 1.0 / self.tick_interval_s.mean if self.tick_interval_s.count else math.nan
        return values

    def clear_window(self) -> None:
        self.tick_interval_s.clear()
        self.command_latency_s.clear()


class BridgeCore:
    """One robot, its spec, its record stream, the command hold, the timeout and the e-stop (module docstring)."""

    def __init__(self, robot: Robot, config: BridgeConfig) -> None:
        self.robot = robot
        self.config = config
        spec = robot.spec
        self.spec = EnvSpec(
            sim_id=config.sim_id,
            env_id=spec.env_id,
            seed=config.seed,
            observation_size=spec.observation_size,
            goal_size=spec.goal_size,
            action_size=spec.action_size,
            action_names=spec.action_names,
            action_low=spec.action_low,
            action_high=spec.action_high,
            max_episode_steps=spec.max_episode_steps,
            dt=config.period_s,
            mode="free_running",
            step_timeout_s=config.command_timeout_s,
            joint_names=spec.joint_names,
        )
        self._low = np.asarray(spec.action_low, dtype=np.float64)
        self._high = np.asarray(spec.action_high, dtype=np.float64)
        self._zeros: FloatArray = np.zeros(spec.action_size)
        self.statistics = BridgeStatistics()
        self.estopped = config.start_estopped
        self._episode = config.first_episode - 1
        self._goal: FloatArray = np.zeros(spec.goal_size)
        self._held: FloatArray | None = None
        self._held_step = -1
        self._held_since_s = 0.0
        self._timed_out = False
        self._reset_due = True
        self._first_reset = True
        self._tick_times: dict[int, float] = {}
        self._last_tick_s: float | None = None
        self.current: StepRecord | None = None
        """The last record yielded (None before the first tick)."""

    # ---- inputs -----------------------------------------------------------------------------------------------
    def on_command(self, episode: int, step: int, action: FloatArray, now_s: float) -> CommandResult:
        """Classify a decoded command and hold it if it is valid and new (module docstring)."""
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self._low.shape:
            return self._count(CommandResult.WRONG_SIZE)
        if not np.isfinite(action).all():
            return self._count(CommandResult.NON_FINITE)
        if self.estopped:
            return self._count(CommandResult.ESTOPPED)
        current = (self._episode, self.current.step) if self.current is not None else (self._episode, -1)
        if episode != current[0] or not self._held_step < step <= current[1]:
            if episode == current[0] and step == self._held_step:
                return self._count(CommandResult.DUPLICATE)
            return self._count(CommandResult.STALE if (episode, step) < current else CommandResult.EARLY)
        clipped = np.clip(action, self._low, self._high)
        result = CommandResult.HELD if np.array_equal(clipped, action) else CommandResult.CLIPPED
        self._held, self._held_step, self._held_since_s, self._timed_out = clipped, step, now_s, False
        produced = self._tick_times.get(step)
        if produced is not None:
            self.statistics.command_latency_s.add(now_s - produced)
        return self._count(result)

    def count_malformed(self, violation: Violation) -> CommandResult:
        """A message that did not decode as a JointCommand (its ``ContractError``'s kind); never held."""
        results = {Violation.WRONG_SIZE: CommandResult.WRONG_SIZE, Violation.NON_FINITE: CommandResult.NON_FINITE}
        return self._count(results.get(violation, CommandResult.MALFORMED))

    def set_estop(self, engaged: bool, now_s: float) -> bool:
        """Engage or clear the e-stop; True if that changed it. Either way the held command is forgotten."""
        if engaged == self.estopped:
            return False
        self.estopped = engaged
        if engaged:
            self.statistics.estop_engagements += 1
        self._held, self._held_since_s, self._timed_out = None, now_s, False
        return True

    def request_reset(self) -> None:
        """Abandon the current episode: the next tick (once the e-stop is clear) starts a new one."""
        self._reset_due = True

    # ---- the control period ---------------------------------------------------------------------------------
    def tick(self, now_s: float) -> tuple[StepRecord, ...]:
        """One control period: apply, observe, yield the new record (or the next episode's step 0)."""
        stats = self.statistics
        if self._last_tick_s is not None:
            interval = now_s - self._last_tick_s
            stats.tick_interval_s.add(interval)
            if interval > OVERRUN_FACTOR * self.config.period_s:
                stats.overruns += 1
        self._last_tick_s = now_s
        stats.ticks += 1
        if self.estopped:
            stats.estopped_ticks += 1
        if self._reset_due or self.current is None:
            if self.estopped:
                return ()
            return (self._reset(now_s),)
        action = None if self.estopped else self._action(now_s)
        if action is not None:
            self.robot.apply(action.copy())
            stats.actions_applied += 1
        step = self.current.step + 1
        record = self._record(step, self._zeros if action is None else action)
        self._tick_times[step] = now_s
        self._reset_due = record.truncated
        self.current = record
        return (record,)

    def _action(self, now_s: float) -> FloatArray | None:
        timeout = self.config.command_timeout_s
        if self._held is None or timeout == 0 or now_s - self._held_since_s <= timeout:
            return self._held
        if not self._timed_out:
            self.statistics.timeouts += 1
            self._timed_out = True
        self.statistics.timeout_ticks += 1
        if self.config.timeout_action is TimeoutAction.ZERO:
            return self._zeros
        return self._held

    def _reset(self, now_s: float) -> StepRecord:
        seed = self.config.seed if self._first_reset else None
        self._first_reset = False
        self.robot.reset(seed)
        self._goal = checked_vector(self.robot.next_goal(), self.spec.goal_size, "robot.next_goal()")
        self._episode += 1
        self.statistics.episodes += 1
        self._held, self._held_step, self._held_since_s, self._timed_out = None, -1, now_s, False
        self._reset_due = False
        self._tick_times = {0: now_s}
        self.current = self._record(0, self._zeros)
        return self.current

    def _record(self, step: int, action: FloatArray) -> StepRecord:
        robot = self.robot
        observation = checked_vector(robot.observe(), self.spec.observation_size, "robot.observe()")
        achieved = checked_vector(robot.achieved_goal(), self.spec.goal_size, "robot.achieved_goal()")
        reward = float(robot.compute_reward(achieved, self._goal)) if step > 0 else 0.0
        return StepRecord(
            episode=self._episode,
            step=step,
            observation=observation,
            achieved_goal=achieved,
            desired_goal=self._goal.copy(),
            action=np.asarray(action, dtype=np.float64).copy(),
            reward=reward,
            terminated=False,
            truncated=step >= self.spec.max_episode_steps,
            is_success=bool(robot.is_success(achieved, self._goal)),
        )

    def _count(self, result: CommandResult) -> CommandResult:
        self.statistics.commands[result] += 1
        return result

    @property
    def timed_out(self) -> bool:
        """The held command is stale (the last tick applied the timeout action)."""
        return self._timed_out
