"""``RosGoalEnv``: a ``gymnasium.Env`` whose steps run on a remote ``pher_sim_node`` through the contract.

Any gymnasium learner (Stable-Baselines3, CleanRL, …) can train through the ROS stack unchanged: the spaces are
those of ``gym.make(env_id)`` (``Dict`` of float64 ``Box`` for observation/achieved_goal/desired_goal, float32
``Box`` action), and ``step``/``reset`` return what the local env would.

Semantics:

- ``step(action)``: clips the action to the action bounds (as gymnasium-robotics does inside ``step``; the sim
  rejects out-of-range commands), publishes ``JointCommand(e, k, action)`` and waits for record ``(e, k+1)``.
  ``info`` holds ``is_success`` (float, like the local env's); ``last_record`` is the full step record
  (episode and step ids included: they are not in ``info``, which must not depend on history).
- ``reset(seed=s)``: sets the sim node's ``seed`` parameter to ``s`` and calls its ``reset`` service, so the remote
  env runs ``env.reset(seed=s)``; the observation is that of the new episode's step 0.
- An abandoned episode: if the sim answers ``step`` with a later episode's step 0 (its env failed on that step,
  docs/sim_node.md *Env failures*, or another client reset it), ``step`` raises :class:`EpisodeAbandonedError`
  at once, with no transition (none happened), and the next ``reset()`` (no seed) returns that episode's step 0.
- ``reset()`` (no seed): if the last record closed an episode, the sim has already started the next one
  (``env.reset()``, RNG continued) and its step 0 is returned. If no record has been seen yet and the sim's
  current record is a step 0, that episode is adopted (so a fresh sim's seeded first episode is used).
  Otherwise the ``reset`` service starts a new, unseeded episode.

So ``reset(seed=s)`` followed by steps and unseeded resets matches a local ``gym.make(env_id)`` driven the
same way, bit for bit.
"""

from __future__ import annotations

import time
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
import numpy.typing as npt
import rclpy
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from pher_msgs_py import ContractError, EnvSpec, StepRecord, qos_profiles, topics
from pher_msgs_py.fast_codec import DecodedStep, RawCommandCodec, RawStepCodec
from pher_msgs_py.ros_env import ensure_ros_isolation
from pher_sim_node.direct import DirectReader

Observation = dict[str, npt.NDArray[np.float64]]
SERVICE_DISCOVERY_S = 30.0
"""Longest wait for the sim's reset/parameter services to be discovered (slow on a loaded machine)."""


def qualified_node_name(endpoints: Any) -> str | None:
    """``/namespace/name`` of the first endpoint whose node discovery has already named; None if none has."""
    for endpoint in endpoints:
        if "_UNKNOWN_" not in endpoint.node_name + endpoint.node_namespace:
            return f"{endpoint.node_namespace.rstrip('/')}/{endpoint.node_name}"
    return None


class RemoteSimError(RuntimeError):
    """The remote sim did not answer as the contract requires (no spec, no record, failed service call)."""


class EpisodeAbandonedError(RemoteSimError):
    """The sim answered a step with a new episode's step 0: it abandoned the episode (its env failed on that
    step, docs/sim_node.md, or another client reset it). No transition came back; call ``reset()``, which
    returns that new episode's first observation."""


class RosGoalEnv(gym.Env[Observation, npt.NDArray[np.float32]]):
    """A gymnasium goal env backed by ``/pher/<sim_id>`` (see the module docstring)."""

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 - declared so by gymnasium.Env

    def __init__(
        self,
        sim_id: str,
        context: Context | None = None,
        spec_timeout_s: float = 30.0,
        step_timeout_s: float = 10.0,
        node_name: str | None = None,
    ) -> None:
        """Create a private node (in ``context``, or in a context of its own) and wait for the latched spec."""
        super().__init__()
        self.sim_id = topics.check_sim_id(sim_id)
        self.step_timeout_s = step_timeout_s
        self._own_context = context is None
        if context is None:
            ensure_ros_isolation()
            context = Context()
            rclpy.init(context=context)
        self._context = context
        self.node = Node(node_name or f"ros_goal_env_{sim_id}_{id(self):x}", context=context)
        self._executor = SingleThreadedExecutor(context=context)
        self._executor.add_node(self.node)
        self._spec_messages: list[String] = []
        self.node.create_subscription(
            String, topics.spec_topic(sim_id), self._spec_messages.append, qos_profiles.LATCHED_QOS
        )
        self._steps: DirectReader[Float64MultiArray] = DirectReader(
            self.node, Float64MultiArray, topics.step_topic(sim_id), qos_profiles.STEP_QOS, raw=True
        )
        self._command_pub = self.node.create_publisher(
            Float64MultiArray, topics.command_topic(sim_id), qos_profiles.COMMAND_QOS
        )
        self._reset_client = self.node.create_client(Trigger, topics.reset_service(sim_id))
        self._parameter_client: Any = None
        self._reward_env: gym.Env[Any, Any] | None = None
        self.sim_spec = self._wait_for_spec(spec_timeout_s)
        self.sizes = self.sim_spec.sizes
        goal_box = gym.spaces.Box(-np.inf, np.inf, (self.sim_spec.goal_size,), np.float64)
        self.observation_space = gym.spaces.Dict(  # type: ignore[assignment]
            {
                "observation": gym.spaces.Box(-np.inf, np.inf, (self.sim_spec.observation_size,), np.float64),
                "achieved_goal": goal_box,
                "desired_goal": goal_box,
            }
        )
        self._low = np.asarray(self.sim_spec.action_low, dtype=np.float64)
        self._high = np.asarray(self.sim_spec.action_high, dtype=np.float64)
        self.action_space = gym.spaces.Box(
            self._low.astype(np.float32), self._high.astype(np.float32), dtype=np.float32
        )
        self._last: DecodedStep | None = None
        self._abandoned_by: DecodedStep | None = None
        """The step 0 with which the sim answered a step of an episode it abandoned (EpisodeAbandonedError)."""
        self._codec = RawStepCodec(self.sizes)
        self._encoder = RawCommandCodec(self.sim_spec.action_size)
        self._wait_for_subscribers(spec_timeout_s)

    @property
    def last_record(self) -> StepRecord | None:
        """The step record behind the last ``reset``/``step`` result (ids, applied action, flags)."""
        return None if self._last is None else self._last.to_record()

    # ---- gymnasium API ------------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Observation, dict[str, Any]]:
        super().reset(seed=seed)
        last = self._last
        abandoned_by, self._abandoned_by = self._abandoned_by, None
        if seed is None and abandoned_by is not None:
            record = abandoned_by  # the sim's current episode, started when it abandoned ours
        elif seed is not None:
            self._set_remote_seed(int(seed))
            record = self._wait_for_episode(self._call_reset())
        elif last is not None and last.done:
            record = self._wait_for(lambda r: r.episode == last.episode + 1 and r.step == 0, "the next episode")
        elif last is None:
            record = self._wait_for(lambda _r: True, "the current record")
            if record.step != 0:
                record = self._wait_for_episode(self._call_reset())
        else:
            record = self._wait_for_episode(self._call_reset())
        self._last = record
        return self._observation(record), self._info(record)

    def step(self, action: npt.ArrayLike) -> tuple[Observation, SupportsFloat, bool, bool, dict[str, Any]]:
        last = self._last
        if last is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        if last.done:
            raise gym.error.ResetNeeded(f"episode {last.episode} is over; call reset()")
        command_action = np.clip(np.asarray(action, dtype=np.float64).reshape(-1), self._low, self._high)
        if command_action.shape != self._low.shape or not np.all(np.isfinite(command_action)):
            raise ValueError(f"action must be {self._low.shape} finite values, got {np.asarray(action)!r}")
        message = self._encoder.encode(last.episode, last.step, command_action)
        self._command_pub.publish(message)
        record = self._wait_for(
            lambda r: (r.episode == last.episode and r.step == last.step + 1) or (r.episode > last.episode and r.step == 0),
            f"step {last.step + 1}", resend=message,
        )  # fmt: skip
        if record.episode != last.episode:
            self._abandoned_by = record
            self._last = None
            raise EpisodeAbandonedError(
                f"sim {self.sim_id} abandoned episode {last.episode} at its step {last.step} and started episode "
                f"{record.episode} (an env failure on the sim, or a reset by another client); call reset()"
            )
        self._last = record
        return self._observation(record), record.reward, record.terminated, record.truncated, self._info(record)

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> Any:
        """The env's own ``compute_reward``, evaluated locally (pure and vectorized: no round trip).

        Built once by the env factory from the spec's ``env_id`` and ``env_module`` (the same task the sim runs), so HER
        learners (e.g. Stable-Baselines3's ``HerReplayBuffer``) can relabel goals: for Fetch
        ``r = -(‖ag - g‖ > 0.05)`` per row, for Hand the position/rotation thresholds of the env.
        """
        if self._reward_env is None:
            from pher_sim_node.envs import EnvRef, make_env

            self._reward_env = make_env(EnvRef(self.sim_spec.env_id, self.sim_spec.env_module))
        return self._reward_env.unwrapped.compute_reward(achieved_goal, desired_goal, info)  # type: ignore[attr-defined]

    def close(self) -> None:
        if getattr(self, "node", None) is None:
            return
        self._executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.node = None  # type: ignore[assignment]
        if self._own_context:
            self._context.try_shutdown()
        if self._reward_env is not None:
            self._reward_env.close()
            self._reward_env = None
        super().close()

    # ---- helpers ------------------------------------------------------------------------------------
    def _spin_until(self, predicate: Any, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not predicate():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return bool(predicate())
            self._executor.spin_once(timeout_sec=min(0.05, remaining))
        return True

    def _wait_for_spec(self, timeout_s: float) -> EnvSpec:
        if not self._spin_until(lambda: bool(self._spec_messages), timeout_s):
            raise RemoteSimError(f"no spec on {topics.spec_topic(self.sim_id)} within {timeout_s}s")
        try:
            spec = EnvSpec.from_msg(self._spec_messages[-1])
        except ContractError as error:
            raise RemoteSimError(f"bad spec from {self.sim_id}: {error}") from None
        if spec.batch:
            raise RemoteSimError(
                f"sim {self.sim_id} is stepped by the batch process {spec.batch} (its records travel in step "
                f"batches, docs/topics.md); RosGoalEnv drives a sim with a process of its own (no batch_sim_ids)"
            )
        return spec

    def _wait_for_subscribers(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while self._command_pub.get_subscription_count() == 0 or self._steps.subscription.get_publisher_count() == 0:
            if time.monotonic() > deadline:
                raise RemoteSimError(f"sim {self.sim_id} is not connected (command subscriber / step publisher)")
            time.sleep(0.01)

    def _wait_for(self, predicate: Any, what: str, resend: bytes | None = None) -> DecodedStep:
        """Take step records until one satisfies ``predicate``; others (republished, old) are skipped."""
        deadline = time.monotonic() + self.step_timeout_s
        next_resend = time.monotonic() + 1.0
        while True:
            raw = self._steps.take()
            if raw is not None:
                record = self._codec.decode(raw)
                if record is None:
                    try:
                        message = deserialize_message(raw, Float64MultiArray)
                        record = DecodedStep.from_record(StepRecord.from_msg(message, self.sizes))
                    except ContractError:
                        continue
                if predicate(record):
                    return record
                continue
            now = time.monotonic()
            if now > deadline:
                raise RemoteSimError(f"no {what} from sim {self.sim_id} within {self.step_timeout_s}s")
            if resend is not None and now > next_resend:
                # Idempotent: a duplicate of an applied command is rejected (and counted) by the sim.
                self._command_pub.publish(resend)
                next_resend = now + 1.0
            self._steps.wait(min(0.5, deadline - now))

    def _wait_for_episode(self, episode: int) -> DecodedStep:
        return self._wait_for(lambda r: r.episode == episode and r.step == 0, f"step 0 of episode {episode}")

    def _call(self, client: Any, request: Any, what: str) -> Any:
        started = time.monotonic()
        if not client.wait_for_service(timeout_sec=max(self.step_timeout_s, SERVICE_DISCOVERY_S)):
            raise RemoteSimError(
                f"{what}: service {client.srv_name} not available on sim {self.sim_id} "
                f"after {time.monotonic() - started:.1f}s"
            )
        future = client.call_async(request)
        self._executor.spin_until_future_complete(future, timeout_sec=self.step_timeout_s)
        if not future.done() or future.result() is None:
            raise RemoteSimError(f"{what}: no response from sim {self.sim_id}")
        return future.result()

    def _call_reset(self) -> int:
        response = self._call(self._reset_client, Trigger.Request(), "reset")
        if not response.success or not response.message.startswith("episode "):
            raise RemoteSimError(f"reset of sim {self.sim_id} failed: {response.message}")
        return int(response.message.split()[1])

    def _set_remote_seed(self, seed: int) -> None:
        if self._parameter_client is None:
            self._parameter_client = self.node.create_client(SetParameters, self._sim_node_name() + "/set_parameters")
        value = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=seed)
        request = SetParameters.Request(parameters=[ParameterMsg(name="seed", value=value)])
        response = self._call(self._parameter_client, request, "set seed")
        if not response.results or not response.results[0].successful:
            reason = response.results[0].reason if response.results else "no result"
            raise RemoteSimError(f"sim {self.sim_id} refused seed {seed}: {reason}")

    def _sim_node_name(self) -> str:
        """Fully qualified name of the node that publishes the spec (robust to ``__node``/``__ns`` remaps).

        Discovery can report an endpoint before its node's name (``_NODE_NAME_UNKNOWN_``), so this waits.
        """
        topic = topics.spec_topic(self.sim_id)
        deadline = time.monotonic() + SERVICE_DISCOVERY_S
        while True:
            name = qualified_node_name(self.node.get_publishers_info_by_topic(topic))
            if name is not None:
                return name
            if time.monotonic() > deadline:
                raise RemoteSimError(f"no named node publishes {topic} after {SERVICE_DISCOVERY_S}s")
            time.sleep(0.02)

    def _observation(self, record: DecodedStep) -> Observation:
        return {
            "observation": record.observation.copy(),
            "achieved_goal": record.achieved_goal.copy(),
            "desired_goal": record.desired_goal.copy(),
        }

    @staticmethod
    def _info(record: DecodedStep) -> dict[str, Any]:
        return {"is_success": float(record.is_success)}
