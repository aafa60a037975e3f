"""Fault injection into a real goal env, for the env-failure tests (a test helper, not a test module).

:class:`FaultyEnv` wraps a real gymnasium-robotics env (real MuJoCo) and makes one chosen ``step`` call fail in
one of the ways a physics run can: the env raises before or after stepping, or it returns a NaN observation or
reward. With ``resets_fail`` every reset after the fault raises too.

Run as a module, it is a real ``pher_sim_node`` process whose env number ``<env index>`` of ``PHER_TEST_FAULT``
(0 = the first the process makes; in a batch, env ``j`` of ``batch_sim_ids``) is wrapped so::

    PHER_TEST_FAULT="1:3:raise_after" python -m tests.pher_sim_node.faults --ros-args -p env_id:=FetchReach-v4 ...

``PHER_TEST_FAULT`` is ``<env index>:<step call>:<kind>[:resets_fail]``, the step call counted from 1 over the
env's life. Everything else (the node, DDS, the other envs) is the real thing.
"""

from __future__ import annotations

import os
import sys
from enum import Enum
from typing import Any

import gymnasium as gym
import numpy as np


class Fault(Enum):
    RAISE_BEFORE = "raise_before"
    """``step`` raises without stepping the physics."""
    RAISE_AFTER = "raise_after"
    """``step`` steps the physics, then raises (a failure in the env's Python after MuJoCo ran)."""
    NAN_OBSERVATION = "nan_observation"
    """``step`` returns an observation with a NaN."""
    NAN_REWARD = "nan_reward"
    """``step`` returns a NaN reward."""


class InjectedFaultError(RuntimeError):
    """What a :class:`FaultyEnv` raises."""


class FaultyEnv(gym.Wrapper[Any, Any, Any, Any]):
    """A real env whose ``fail_at``-th ``step`` call (from 1) fails as ``fault`` says."""

    def __init__(self, env: gym.Env[Any, Any], fail_at: int, fault: Fault, resets_fail: bool = False) -> None:
        super().__init__(env)
        self.fail_at, self.fault, self.resets_fail = fail_at, fault, resets_fail
        self.step_calls = 0
        self.physics_steps = 0
        """Step calls that reached the physics (RAISE_BEFORE's does not)."""
        self.failed = False

    def step(self, action: Any) -> Any:
        self.step_calls += 1
        failing = self.step_calls == self.fail_at
        if failing and self.fault is Fault.RAISE_BEFORE:
            self.failed = True
            raise InjectedFaultError(f"injected before step call {self.step_calls}")
        observation, reward, terminated, truncated, info = self.env.step(action)
        self.physics_steps += 1
        if not failing:
            return observation, reward, terminated, truncated, info
        self.failed = True
        if self.fault is Fault.RAISE_AFTER:
            raise InjectedFaultError(f"injected after step call {self.step_calls}")
        if self.fault is Fault.NAN_OBSERVATION:
            observation = dict(observation, observation=np.full_like(observation["observation"], np.nan))
        else:
            reward = float("nan")
        return observation, reward, terminated, truncated, info

    def reset(self, **kwargs: Any) -> Any:
        if self.failed and self.resets_fail:
            raise InjectedFaultError("injected: the env cannot reset")
        return self.env.reset(**kwargs)


def parse(text: str) -> tuple[int, int, Fault, bool]:
    """``"<env index>:<step call>:<kind>[:resets_fail]"`` → its parts."""
    parts = text.split(":")
    if len(parts) not in (3, 4) or (len(parts) == 4 and parts[3] != "resets_fail"):
        raise ValueError(f"PHER_TEST_FAULT must be <env index>:<step call>:<kind>[:resets_fail], got {text!r}")
    return int(parts[0]), int(parts[1]), Fault(parts[2]), len(parts) == 4


def install(text: str) -> None:
    """Wrap the ``index``-th env this process makes (through ``pher_sim_node.envs.make_env``)."""
    from pher_sim_node import envs

    index, fail_at, fault, resets_fail = parse(text)
    real_make_env = envs.make_env
    made = [0]

    def make_env(*args: Any, **kwargs: Any) -> gym.Env[Any, Any]:
        env = real_make_env(*args, **kwargs)
        made[0] += 1
        return FaultyEnv(env, fail_at, fault, resets_fail) if made[0] - 1 == index else env

    envs.make_env = make_env  # type: ignore[assignment]


if __name__ == "__main__":
    install(os.environ["PHER_TEST_FAULT"])
    from pher_sim_node.__main__ import main

    sys.exit(main())
