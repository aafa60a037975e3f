"""The environment spec: what a sim publishes, latched, on ``/pher/<sim>/spec`` as ``std_msgs/String`` JSON.

Keys (all required, no others): ``contract_version``, ``sim_id``, ``env_id``, ``seed``, ``observation_size``,
``goal_size``, ``action_size``, ``action_names``, ``action_low``, ``action_high``, ``max_episode_steps``, ``dt``,
``mode``, ``step_timeout_s``, ``joint_names``, ``segments`` (the step record's ``[label, size]`` pairs, derived,
for self-description); optional: ``batch``, present only for a sim served by a batch process (the batch id:
its records and commands travel on ``/pher/<batch>/step_batch`` and ``/pher/<batch>/command_batch``, see
:mod:`pher_msgs_py.batch`); ``env_module``, present only when the env is registered by a module that must be
imported before ``gym.make(env_id)`` (a learner makes the same env from ``env_module``, ``env_id`` and
``max_episode_steps``); ``joint_states``, present (``false``) only for an env without a MuJoCo model, whose sim
publishes no joint_states topic. So a sim of the paper's envs announces what it always did. Floats are written
with ``repr`` precision, so they round-trip exactly.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields
from typing import Any, Protocol

import numpy as np

from pher_msgs_py.errors import ContractError, Violation
from pher_msgs_py.labelled import FloatArray
from pher_msgs_py.step import SEGMENTS, SegmentSizes
from pher_msgs_py.topics import CONTRACT_VERSION, check_sim_id

RECORD = "EnvSpec"
OPTIONAL_KEYS = ("batch", "env_module", "joint_states")
"""Keys written only when they differ from their defaults (``""``, ``""``, ``true``)."""


class _StringMessage(Protocol):
    """A ``std_msgs/String``: rclpy's or rosbags'."""

    @property
    def data(self) -> str: ...


def _segments(observation: int, goal: int, action: int) -> list[list[Any]]:
    sizes = {"observation": observation, "achieved_goal": goal, "desired_goal": goal, "action": action}
    return [[name, sizes.get(name, 1)] for name in SEGMENTS]


@dataclass(frozen=True)
class EnvSpec:
    """Description of one simulator instance and its task."""

    sim_id: str
    env_id: str
    seed: int
    observation_size: int
    goal_size: int
    action_size: int
    action_names: tuple[str, ...]
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    max_episode_steps: int
    dt: float
    mode: str = "lockstep"
    step_timeout_s: float = 0.0
    joint_names: tuple[str, ...] = ()
    contract_version: int = CONTRACT_VERSION
    batch: str = ""
    """The batch process serving this sim (``""``: the sim's own step and joint_command topics)."""
    env_module: str = ""
    """The module that registers ``env_id`` (imported before ``gym.make``); ``""``: none needed."""
    joint_states: bool = True
    """Whether the sim publishes ``/pher/<sim>/joint_states`` (false for an env without a MuJoCo model)."""

    def __post_init__(self) -> None:
        try:
            check_sim_id(self.sim_id)
        except ValueError as error:
            raise ContractError(RECORD, "sim_id", Violation.BAD_TYPE, str(error)) from None
        if not isinstance(self.env_id, str) or not self.env_id:
            raise ContractError(RECORD, "env_id", Violation.BAD_TYPE, "must be a non-empty string")
        for name in ("seed", "observation_size", "goal_size", "action_size", "max_episode_steps", "contract_version"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ContractError(RECORD, name, Violation.NON_INTEGER, f"must be an int, got {value!r}")
            if value < (0 if name == "seed" else 1):
                raise ContractError(RECORD, name, Violation.OUT_OF_RANGE, f"must be positive, got {value}")
        if self.contract_version != CONTRACT_VERSION:
            raise ContractError(
                RECORD,
                "contract_version",
                Violation.VERSION_MISMATCH,
                f"is {self.contract_version}, this side speaks {CONTRACT_VERSION}",
            )
        for name in ("action_names", "action_low", "action_high"):
            value = tuple(getattr(self, name))
            object.__setattr__(self, name, value)
            if len(value) != self.action_size:
                raise ContractError(
                    RECORD, name, Violation.WRONG_SIZE, f"has {len(value)} entries, action_size is {self.action_size}"
                )
        if self.batch != "":
            try:
                check_sim_id(self.batch)
            except ValueError as error:
                raise ContractError(RECORD, "batch", Violation.BAD_TYPE, str(error)) from None
        object.__setattr__(self, "joint_names", tuple(self.joint_names))
        if not isinstance(self.env_module, str):
            raise ContractError(RECORD, "env_module", Violation.BAD_TYPE, f"must be a string, got {self.env_module!r}")
        if not isinstance(self.joint_states, bool):
            raise ContractError(
                RECORD, "joint_states", Violation.BAD_TYPE, f"must be a bool, got {self.joint_states!r}"
            )
        for low, high in zip(self.action_low, self.action_high, strict=True):
            if not (math.isfinite(low) and math.isfinite(high) and low < high):
                raise ContractError(
                    RECORD, "action_low", Violation.OUT_OF_RANGE, f"bound [{low}, {high}] is not a finite interval"
                )
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ContractError(RECORD, "dt", Violation.OUT_OF_RANGE, f"must be positive, got {self.dt}")
        if not (math.isfinite(self.step_timeout_s) and self.step_timeout_s >= 0):
            raise ContractError(
                RECORD, "step_timeout_s", Violation.OUT_OF_RANGE, f"must be >= 0, got {self.step_timeout_s}"
            )

    @property
    def sizes(self) -> SegmentSizes:
        return SegmentSizes(self.observation_size, self.goal_size, self.action_size)

    def check_action(self, action: FloatArray) -> None:
        """Raise ``ContractError`` unless ``action`` has the right size and lies within the bounds."""
        if action.shape != (self.action_size,):
            raise ContractError(
                "JointCommand",
                "action",
                Violation.WRONG_SIZE,
                f"has shape {action.shape}, expected ({self.action_size},)",
            )
        low = np.asarray(self.action_low)
        high = np.asarray(self.action_high)
        outside = np.flatnonzero((action < low) | (action > high))
        if outside.size:
            i = int(outside[0])
            raise ContractError(
                "JointCommand",
                "action",
                Violation.OUT_OF_RANGE,
                f"{self.action_names[i]} = {action[i]!r} is outside [{low[i]}, {high[i]}]",
            )

    def to_json(self) -> str:
        payload = asdict(self)
        for key in OPTIONAL_KEYS:
            if payload[key] == getattr(EnvSpec, key):  # the default: left out, as before the key existed
                del payload[key]
        payload["segments"] = _segments(self.observation_size, self.goal_size, self.action_size)
        return json.dumps(payload, allow_nan=False, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> EnvSpec:
        try:
            payload = json.loads(text)
        except json.JSONDecodeError as error:
            raise ContractError(RECORD, "data", Violation.BAD_JSON, f"is not JSON: {error}") from None
        if not isinstance(payload, dict):
            raise ContractError(RECORD, "data", Violation.BAD_JSON, "must be a JSON object")
        names = {f.name for f in fields(cls)}
        missing = sorted(names - payload.keys() - set(OPTIONAL_KEYS))
        extra = sorted(payload.keys() - names - {"segments"})
        if missing:
            raise ContractError(RECORD, missing[0], Violation.MISSING_LABEL, f"missing keys {missing}")
        if extra:
            raise ContractError(RECORD, extra[0], Violation.EXTRA_LABEL, f"unexpected keys {extra}")
        if "segments" in payload:
            expected = _segments(payload["observation_size"], payload["goal_size"], payload["action_size"])
            if payload["segments"] != expected:
                raise ContractError(
                    RECORD,
                    "segments",
                    Violation.WRONG_SIZE,
                    f"{payload['segments']} contradicts the sizes, expected {expected}",
                )
        values = {name: payload[name] for name in names if name in payload}
        for name in ("action_low", "action_high", "dt", "step_timeout_s"):
            value = values[name]
            if isinstance(value, list):
                if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value):
                    raise ContractError(RECORD, name, Violation.BAD_TYPE, f"must hold numbers, got {value!r}")
                values[name] = tuple(float(v) for v in value)
            elif isinstance(value, int | float) and not isinstance(value, bool):
                values[name] = float(value)
            else:
                raise ContractError(RECORD, name, Violation.BAD_TYPE, f"must be numeric, got {value!r}")
        for name in ("action_names", "joint_names"):
            if not isinstance(values[name], list) or not all(isinstance(v, str) for v in values[name]):
                raise ContractError(RECORD, name, Violation.BAD_TYPE, "must be a list of strings")
        if "joint_states" in values and not isinstance(values["joint_states"], bool):
            raise ContractError(
                RECORD, "joint_states", Violation.BAD_TYPE, f"must be a bool, got {values['joint_states']!r}"
            )
        for name in ("sim_id", "env_id", "mode", *(key for key in ("batch", "env_module") if key in values)):
            if not isinstance(values[name], str):
                raise ContractError(RECORD, name, Violation.BAD_TYPE, f"must be a string, got {values[name]!r}")
        return cls(**values)

    @classmethod
    def from_msg(cls, message: _StringMessage) -> EnvSpec:
        """From a ``std_msgs/String`` (rclpy's or rosbags'); :func:`pher_msgs_py.ros_messages.to_msg` writes one."""
        return cls.from_json(message.data)
