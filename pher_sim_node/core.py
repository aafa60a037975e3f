"""The ROS-free simulator core: one gymnasium-robotics goal env driven by the lockstep protocol.

State: the current record ``(episode e, step k)`` that waits for its command, and the last applied
command's ``(e', k')``. A command ``(ce, ck)`` is classified, in this order:

1. structure (``JointCommand.from_msg``): missing/extra labels, bad layout, non-integer or negative ids
   → ``MALFORMED``; action or data of the wrong length → ``WRONG_SIZE``; NaN/inf → ``NON_FINITE``;
2. bounds (``EnvSpec.check_action``): any component outside ``[action_low, action_high]`` → ``OUT_OF_RANGE``.
   Out-of-range commands are **rejected, not clipped** (the contract says such a command is never applied);
3. address (lockstep): ``(ce, ck) == (e, k)`` → applied; ``== (e', k')`` → ``DUPLICATE``;
   lexicographically before ``(e, k)`` → ``STALE``; after it → ``EARLY``.

Applying steps the env once with the action exactly as received (float64) and yields record ``(e, k+1)``
whose ``action`` is that action and ``reward`` the env's reward. If that record closes the episode
(``terminated`` or ``truncated``), the core resets at once and also yields ``(e+1, 0)``.

Seeding: the first reset uses ``seed``; later resets are unseeded, so the env's RNG continues. A new seed
(``set_seed``) applies to the next reset only. Hence ``env = gym.make(env_id); env.reset(seed=seed)``, then
the same actions, with ``env.reset()`` whenever an episode closes (or a reset was requested), reproduces the
stream bit for bit: every episode id is exactly one ``env.reset()`` call.

Timeouts (``on_timeout``, called by the node every ``step_timeout_s`` without a valid command):
``REPUBLISH`` re-sends record ``(e, k)`` unchanged, forever. ``TRUNCATE`` does that ``max_timeout_republish``
times, then closes the episode with a *timeout record* ``(e, k+1)``: the env is not stepped, so
``observation``, ``achieved_goal`` and ``desired_goal`` equal those of ``(e, k)``; ``action`` is zeros (nothing
was applied); ``reward`` is ``compute_reward(achieved_goal, desired_goal, {})`` of that unchanged state;
``is_success`` is 0; ``terminated`` 0, ``truncated`` 1. Then it resets to ``(e+1, 0)``.

Free-running mode (``tick`` at a fixed rate): each tick applies the held action (zeros at each episode
start) to the current step. A command is accepted (held) if it is valid and ``ce == e``,
``last accepted step < ck <= k``; ``ck`` equal to the last accepted step is ``DUPLICATE``, older ``STALE``,
later or another episode ahead ``EARLY``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from enum import Enum
from typing import Any

import numpy as np
import numpy.typing as npt
from std_msgs.msg import Float64MultiArray

from pher_msgs_py import ContractError, EnvSpec, JointCommand, StepRecord, Violation
from pher_msgs_py.fast_codec import CommandDecoder
from pher_msgs_py.labelled import FloatArray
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


class Reject(Enum):
    """Why a command was not applied (one counter each)."""

    STALE = "stale"
    EARLY = "early"
    DUPLICATE = "duplicate"
    WRONG_SIZE = "wrong_size"
    NON_FINITE = "non_finite"
    OUT_OF_RANGE = "out_of_range"
    MALFORMED = "malformed"


class OutcomeKind(Enum):
    APPLIED = "applied"
    """The env was stepped (lockstep command, free-running tick, or timeout truncation)."""
    ACCEPTED = "accepted"
    """Free-running: the action is now held for the next tick."""
    REJECTED = "rejected"
    REPUBLISHED = "republished"


@dataclass(frozen=True)
class Outcome:
    """Result of one input: what happened, and the records to publish, in order."""

    kind: OutcomeKind
    records: tuple[StepRecord, ...] = ()
    reject: Reject | None = None
    detail: str = ""


@dataclass(frozen=True)
class SimConfig:
    """Parameters of one simulator instance (mirrored 1:1 by the node's ROS parameters)."""

    env_id: str
    """A supported gymnasium-robotics goal env id (see :mod:`pher_sim_node.envs`)."""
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

    def __post_init__(self) -> None:
        envs.check_env_id(self.env_id)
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


_VIOLATION_REJECT = {
    Violation.WRONG_SIZE: Reject.WRONG_SIZE,
    Violation.NON_FINITE: Reject.NON_FINITE,
}


def reject_of(error: ContractError) -> Reject:
    """Map a decoding error onto a counter (an out-of-range *action* is OUT_OF_RANGE, a negative id MALFORMED)."""
    if error.violation is Violation.OUT_OF_RANGE and error.field == "action":
        return Reject.OUT_OF_RANGE
    return _VIOLATION_REJECT.get(error.violation, Reject.MALFORMED)


@dataclass
class Counters:
    """Monotone counters, published on /diagnostics."""

    applied: int = 0
    accepted: int = 0
    episodes: int = 0
    timeouts: int = 0
    republished: int = 0
    timeout_truncations: int = 0
    resets_requested: int = 0
    rejected: dict[Reject, int] = field(default_factory=lambda: dict.fromkeys(Reject, 0))
    physics_cpu_s: float = 0.0
    """Thread CPU time spent in ``env.step`` and ``env.reset`` (``time.thread_time``), so that a benchmark can
    subtract the physics from the process's CPU over the same steps. Not a count: not in :meth:`as_dict`."""

    def as_dict(self) -> dict[str, int]:
        values = {
            "commands_applied": self.applied,
            "commands_accepted": self.accepted,
            "episodes_started": self.episodes,
            "timeouts": self.timeouts,
            "republished": self.republished,
            "timeout_truncations": self.timeout_truncations,
            "resets_requested": self.resets_requested,
        }
        values.update({f"rejected_{kind.value}": count for kind, count in self.rejected.items()})
        values["rejected_total"] = sum(self.rejected.values())
        return values


class SimCore:
    """One goal env, its spec, its record stream and the lockstep state machine (see module docstring)."""

    def __init__(self, config: SimConfig) -> None:
        self.config = config
        self.family = envs.check_env_id(config.env_id)
        self.env = envs.make_env(config.env_id, config.max_episode_steps, config.render_size)
        unwrapped: Any = self.env.unwrapped
        self._unwrapped = unwrapped
        self.joints = envs.robot_joints(unwrapped.model)
        action_space: Any = self.env.action_space
        sizes = envs.segment_sizes(self.env)
        registered = self.env.spec.max_episode_steps if self.env.spec is not None else None
        max_steps = config.max_episode_steps or int(registered or 0)
        self.spec = EnvSpec(
            sim_id=config.sim_id,
            env_id=config.env_id,
            seed=config.seed,
            observation_size=sizes.observation,
            goal_size=sizes.goal,
            action_size=sizes.action,
            action_names=envs.action_names(self.family, unwrapped.model, sizes.action),
            action_low=tuple(float(v) for v in action_space.low),
            action_high=tuple(float(v) for v in action_space.high),
            max_episode_steps=max_steps,
            dt=float(unwrapped.dt),
            mode=config.mode.value,
            step_timeout_s=config.step_timeout_s,
            joint_names=self.joints.names,
            batch=config.batch,
        )
        self._action_low = np.asarray(self.spec.action_low, dtype=np.float64)
        self._action_high = np.asarray(self.spec.action_high, dtype=np.float64)
        self._zero_action: FloatArray = np.zeros(sizes.action, dtype=np.float64)
        self._decoder = CommandDecoder(sizes.action)
        self.counters = Counters()
        self.sim_time_s = 0.0
        self._pending_seed: int | None = config.seed
        self._episode = config.first_episode - 1
        self._last_applied: tuple[int, int] | None = None
        self._consecutive_timeouts = 0
        self._held_action: FloatArray = self._zero_action
        self._last_accepted_step = -1
        self.current: StepRecord = self._reset()

    # ---- episode life cycle -------------------------------------------------------------------------
    def set_seed(self, seed: int) -> None:
        """Seed the next reset with ``seed`` (later ones continue unseeded)."""
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**32:
            raise ValueError(f"seed must be an int in [0, 2**32), got {seed!r}")
        self._pending_seed = seed

    def reset(self) -> StepRecord:
        """Start a new episode now (the current one is abandoned without a closing record)."""
        self.counters.resets_requested += 1
        return self._reset()

    def _reset(self) -> StepRecord:
        seed, self._pending_seed = self._pending_seed, None
        if seed is not None:
            self.spec = replace(self.spec, seed=seed)
        start = time.thread_time()
        observation, info = self.env.reset(seed=seed)
        self.counters.physics_cpu_s += time.thread_time() - start
        self._episode += 1
        self.counters.episodes += 1
        self._consecutive_timeouts = 0
        self._held_action = self._zero_action
        self._last_accepted_step = -1
        self.current = self._record(0, observation, self._zero_action, 0.0, False, False, info)
        return self.current

    def _record(
        self,
        step: int,
        observation: dict[str, Any],
        action: FloatArray,
        reward: float,
        terminated: bool,
        truncated: bool,
        info: dict[str, Any],
    ) -> StepRecord:
        return StepRecord(
            episode=self._episode,
            step=step,
            observation=observation["observation"],
            achieved_goal=observation["achieved_goal"],
            desired_goal=observation["desired_goal"],
            action=action,
            reward=float(reward),
            terminated=bool(terminated),
            truncated=bool(truncated),
            is_success=bool(float(info.get("is_success", 0.0)) == 1.0),
        )

    def _apply(self, action: FloatArray) -> tuple[StepRecord, ...]:
        start = time.thread_time()
        observation, reward, terminated, truncated, info = self.env.step(action)
        self.counters.physics_cpu_s += time.thread_time() - start
        self.sim_time_s += self.spec.dt
        self.counters.applied += 1
        self._last_applied = (self._episode, self.current.step)
        self._consecutive_timeouts = 0
        record = self._record(self.current.step + 1, observation, action, float(reward), terminated, truncated, info)
        return self._advance(record)

    def _advance(self, record: StepRecord) -> tuple[StepRecord, ...]:
        if record.done:
            return record, self._reset()
        self.current = record
        return (record,)

    # ---- commands -----------------------------------------------------------------------------------
    def handle_command(self, command: JointCommand | Float64MultiArray) -> Outcome:
        """Validate, classify and (if it is the awaited one) apply a command; never raises on bad input.

        A canonical message takes the fast decoder (:mod:`pher_msgs_py.fast_codec`); anything else goes through
        ``JointCommand.from_msg``, whose typed error names the rejection.
        """
        try:
            if isinstance(command, JointCommand):
                decoded = (command.episode, command.step, command.action)
            else:
                fast = self._decoder.decode(command)
                if fast is None:
                    reference = JointCommand.from_msg(command, self.spec.action_size)
                    fast = (reference.episode, reference.step, reference.action)
                decoded = fast
        except ContractError as error:
            return self._rejected(reject_of(error), str(error))
        return self.handle_decoded(*decoded)

    def handle_decoded(self, episode: int, step: int, action: FloatArray) -> Outcome:
        """Like :meth:`handle_command`, for a command already decoded (ids exact; the action is checked here)."""
        # One vectorized test for the common valid case (NaN fails both comparisons); anything else is classified
        # by the detailed checks below.
        if (
            action.shape != self._action_low.shape
            or not ((action >= self._action_low) & (action <= self._action_high)).all()
        ):
            try:
                if not np.isfinite(action).all():
                    raise ContractError(
                        "JointCommand", "action", Violation.NON_FINITE, f"contains NaN or inf: {action}"
                    )
                self.spec.check_action(action)
            except ContractError as error:
                return self._rejected(reject_of(error), str(error))
        address = (episode, step)
        current = (self._episode, self.current.step)
        if self.config.mode is Mode.FREE_RUNNING:
            return self._hold(action, address, current)
        if address == current:
            return Outcome(OutcomeKind.APPLIED, self._apply(action))
        if address == self._last_applied:
            return self._rejected(Reject.DUPLICATE, f"command for {address} was already applied")
        if address < current:
            return self._rejected(Reject.STALE, f"command for {address}, awaiting {current}")
        return self._rejected(Reject.EARLY, f"command for {address}, awaiting {current}")

    def _hold(self, action: FloatArray, address: tuple[int, int], current: tuple[int, int]) -> Outcome:
        episode, step = address
        if episode == current[0] and self._last_accepted_step < step <= current[1]:
            self._held_action = action
            self._last_accepted_step = step
            self.counters.accepted += 1
            return Outcome(OutcomeKind.ACCEPTED)
        if episode == current[0] and step == self._last_accepted_step:
            return self._rejected(Reject.DUPLICATE, f"command for {address} was already accepted")
        if address < current:
            return self._rejected(Reject.STALE, f"command for {address}, now at {current}")
        return self._rejected(Reject.EARLY, f"command for {address}, now at {current}")

    def _rejected(self, reject: Reject, detail: str) -> Outcome:
        self.counters.rejected[reject] += 1
        return Outcome(OutcomeKind.REJECTED, reject=reject, detail=detail)

    def tick(self) -> Outcome:
        """Free-running: step once with the held action."""
        return Outcome(OutcomeKind.APPLIED, self._apply(self._held_action))

    def on_timeout(self) -> Outcome:
        """No valid command for ``step_timeout_s``: republish, or (TRUNCATE, after N republishes) truncate."""
        self.counters.timeouts += 1
        self._consecutive_timeouts += 1
        policy = self.config.timeout_policy
        if policy is TimeoutPolicy.REPUBLISH or self._consecutive_timeouts <= self.config.max_timeout_republish:
            self.counters.republished += 1
            return Outcome(OutcomeKind.REPUBLISHED, (self.current,))
        self.counters.timeout_truncations += 1
        record = self._timeout_record()
        return Outcome(OutcomeKind.APPLIED, self._advance(record))

    def _timeout_record(self) -> StepRecord:
        current = self.current
        reward = float(self._unwrapped.compute_reward(current.achieved_goal, current.desired_goal, {}))
        return StepRecord(
            episode=current.episode,
            step=current.step + 1,
            observation=current.observation,
            achieved_goal=current.achieved_goal,
            desired_goal=current.desired_goal,
            action=self._zero_action,
            reward=reward,
            terminated=False,
            truncated=True,
            is_success=False,
        )

    # ---- views for the node -------------------------------------------------------------------------
    def joint_state(self) -> tuple[Sequence[str], FloatArray, FloatArray, FloatArray]:
        """(names, positions, velocities, actuator efforts) of the robot's joints, all the same length."""
        data = self._unwrapped.data
        return (
            self.joints.names,
            np.asarray(data.qpos[self.joints.qpos_index], dtype=np.float64),
            np.asarray(data.qvel[self.joints.dof_index], dtype=np.float64),
            np.asarray(data.qfrc_actuator[self.joints.dof_index], dtype=np.float64),
        )

    def goal_pose(self) -> tuple[FloatArray, FloatArray]:
        """(position xyz, orientation quaternion w x y z) of the desired goal (identity rotation for Fetch)."""
        goal = self.current.desired_goal
        if goal.size >= 7:
            return goal[:3].copy(), goal[3:7].copy()
        return goal[:3].copy(), np.array([1.0, 0.0, 0.0, 0.0])

    def render(self) -> npt.NDArray[np.uint8] | None:
        """An RGB frame (height, width, 3), or None if rendering is disabled."""
        if self.config.render_size is None:
            return None
        frame = self.env.render()
        return None if frame is None else np.ascontiguousarray(np.asarray(frame, dtype=np.uint8))

    def close(self) -> None:
        self.env.close()
