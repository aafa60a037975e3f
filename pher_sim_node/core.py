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

Env failures: if ``env.step`` raises, or returns what no record may carry (a NaN or inf observation, goal or
reward), the transition is lost and the env's state is suspect. The core then *abandons* the episode, as a reset
request would: no closing record, no record ``(e, k+1)``, the failure counted (``env_failures``) and described in
the outcome, and the env reset to ``(e+1, 0)``, which is yielded. Episodes ``< e`` and the other envs of a batch are
untouched; the learner drops ``e`` as incomplete. A reset that fails (raises or yields a non-finite record) is
:class:`EnvResetError`: the sim cannot go on, and its node ends so that a supervisor respawns it.

Free-running mode (``tick`` at a fixed rate): each tick applies the held action (zeros at each episode
start) to the current step. A command is accepted (held) if it is valid and ``ce == e``,
``last accepted step < ck <= k``; ``ck`` equal to the last accepted step is ``DUPLICATE``, older ``STALE``,
later or another episode ahead ``EARLY``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np
import numpy.typing as npt

from pher_msgs_py import ContractError, EnvSpec, JointCommand, StepRecord, Violation
from pher_msgs_py.fast_codec import CommandDecoder
from pher_msgs_py.labelled import FloatArray, MultiArray
from pher_sim_node import env_catalog, envs
from pher_sim_node.config import Mode, SimConfig, TimeoutPolicy
from pher_sim_node.outcomes import Counters, EnvResetError, Outcome, OutcomeKind, Reject, reject_of


class SimCore:
    """One goal env, its spec, its record stream and the lockstep state machine (see module docstring)."""

    def __init__(self, config: SimConfig) -> None:
        self.config = config
        self.env = envs.make_env(config.env_ref, config.max_episode_steps, config.render_size)
        unwrapped: Any = self.env.unwrapped
        self._unwrapped = unwrapped
        self.joints = env_catalog.env_joints(config.env_id, unwrapped)
        """The joints joint_states reports; None: the env has no MuJoCo model and the sim no joint_states."""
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
            action_names=env_catalog.action_names(config.env_id, unwrapped, sizes.action),
            action_low=tuple(float(v) for v in action_space.low),
            action_high=tuple(float(v) for v in action_space.high),
            max_episode_steps=max_steps,
            dt=env_catalog.step_seconds(unwrapped),
            mode=config.mode.value,
            step_timeout_s=config.step_timeout_s,
            joint_names=self.joints.names if self.joints is not None else (),
            batch=config.batch,
            env_module=config.env_module,
            joint_states=self.joints is not None,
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
        self.last_failure = ""
        """The last env failure, ``"<step address>: <exception type>: <message>"``; "" if none."""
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
        """Reset the env to episode ``e+1``, step 0; :class:`EnvResetError` if the env cannot."""
        seed, self._pending_seed = self._pending_seed, None
        if seed is not None:
            self.spec = replace(self.spec, seed=seed)
        start = time.thread_time()
        try:
            try:
                observation, info = self.env.reset(seed=seed)
            finally:  # the physics alone: benchmarks subtract it from the process's CPU
                self.counters.physics_cpu_s += time.thread_time() - start
            self._episode += 1
            record = self._record(0, observation, self._zero_action, 0.0, False, False, info)
        except Exception as error:
            raise EnvResetError(f"{self.config.sim_id}: env.reset failed: {type(error).__name__}: {error}") from error
        self.counters.episodes += 1
        self._consecutive_timeouts = 0
        self._held_action = self._zero_action
        self._last_accepted_step = -1
        self.current = record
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
            is_success=envs.success_of(info) == 1.0,
        )

    def _apply(self, action: FloatArray) -> Outcome:
        """Step the env once: APPLIED with record ``(e, k+1)`` (and ``(e+1, 0)`` if it closes the episode), or,
        if the env fails, ABANDONED with ``(e+1, 0)``."""
        step = self.current.step
        start = time.thread_time()
        try:
            try:
                observation, reward, terminated, truncated, info = self.env.step(action)
            finally:  # the physics alone, as in _reset
                self.counters.physics_cpu_s += time.thread_time() - start
            record = self._record(step + 1, observation, action, float(reward), terminated, truncated, info)
        except Exception as error:  # MuJoCo, the env's Python, or the record's finiteness check
            return self._abandon(error)
        self.sim_time_s += self.spec.dt
        self.counters.applied += 1
        self._last_applied = (self._episode, step)
        self._consecutive_timeouts = 0
        return Outcome(OutcomeKind.APPLIED, self._advance(record))

    def _abandon(self, error: Exception) -> Outcome:
        """The env failed on the step from ``(e, k)``: count it, reset to ``(e+1, 0)`` (module docstring)."""
        self.counters.env_failures += 1
        self.last_failure = f"({self._episode}, {self.current.step}): {type(error).__name__}: {error}"
        detail = f"env failed on the step from {self.last_failure}; episode {self._episode} abandoned"
        return Outcome(OutcomeKind.ABANDONED, (self._reset(),), detail=detail)

    def _advance(self, record: StepRecord) -> tuple[StepRecord, ...]:
        if record.done:
            return record, self._reset()
        self.current = record
        return (record,)

    # ---- commands -----------------------------------------------------------------------------------
    def handle_command(self, command: JointCommand | MultiArray) -> Outcome:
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
            return self._apply(action)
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
        return self._apply(self._held_action)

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
        """(names, positions, velocities, actuator efforts) of the robot's joints, all the same length
        (all empty for an env without joints)."""
        if self.joints is None:
            empty = np.zeros(0)
            return (), empty, empty, empty
        data = self._unwrapped.data
        return (
            self.joints.names,
            np.asarray(data.qpos[self.joints.qpos_index], dtype=np.float64),
            np.asarray(data.qvel[self.joints.dof_index], dtype=np.float64),
            np.asarray(data.qfrc_actuator[self.joints.dof_index], dtype=np.float64),
        )

    def goal_pose(self) -> tuple[FloatArray, FloatArray]:
        """(position xyz, orientation quaternion w x y z) of the desired goal (identity rotation for Fetch).

        A goal of fewer than 3 coordinates (PointMaze's x, y) is padded with zeros."""
        goal = self.current.desired_goal
        if goal.size >= 7:
            return goal[:3].copy(), goal[3:7].copy()
        position = np.zeros(3)
        position[: min(3, goal.size)] = goal[:3]
        return position, np.array([1.0, 0.0, 0.0, 0.0])

    def render(self) -> npt.NDArray[np.uint8] | None:
        """An RGB frame (height, width, 3), or None if rendering is disabled."""
        if self.config.render_size is None:
            return None
        frame = self.env.render()
        return None if frame is None else np.ascontiguousarray(np.asarray(frame, dtype=np.uint8))

    def close(self) -> None:
        self.env.close()
