"""The one env factory of the stack: every sim, learner, trainer, worker and script makes its env here.

An env is named by an *env reference*: a registered gymnasium id (``FetchPush-v4``), optionally with the
module that registers it, either as gymnasium's ``MODULE:ID`` form or as a separate ``module``
(``--env-module`` / ``env_module:=``). :func:`make_env` imports the module, then ``gym.make``\\ s the id.

Any registered *goal env* is served. :func:`check_env_id` (the front doors, the nodes at start-up) refuses
anything else with a :class:`UnsupportedEnvError` whose one line names the first rule broken:

1. the module imports;
2. the id is registered (after the import);
3. ``gym.make`` succeeds;
4. the observation space is a ``Dict`` with ``observation``, ``achieved_goal`` and ``desired_goal``, each a
   1-D ``Box``; ``achieved_goal`` and ``desired_goal`` have the same shape;
5. the action space is a 1-D ``Box`` with finite bounds, ``low < high``;
6. the env has a ``max_episode_steps`` (from its registration, or given);
7. ``unwrapped.compute_reward(achieved_goal, desired_goal, info)`` exists and is vectorised: for a batch of
   :data:`BATCH_PROBE` goal pairs it returns :data:`BATCH_PROBE` rewards;
8. the env's action names and reward bounds, if it declares them (:mod:`pher_sim_node.env_catalog`), are valid;
9. after a reset and one step, the step's ``info`` has a success signal, ``is_success`` or ``success``
   (read through :func:`success_of`).

Rules 1-8 are checked on every env :func:`make_env` returns (they do not step it, so they change no env
state); rule 9 needs a step and is checked once per process, on a separate env, by :func:`check_env_id`.
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import io
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from pher_msgs_py.step import SegmentSizes
from pher_sim_node import env_catalog

# gymnasium_robotics prints a notice about the Adroit envs (not served here) on import; keep stderr for errors.
with contextlib.redirect_stderr(io.StringIO()):
    import gymnasium_robotics

gym.register_envs(gymnasium_robotics)

GOAL_KEYS = ("observation", "achieved_goal", "desired_goal")
SUCCESS_KEYS = ("is_success", "success")
"""The info keys of the success signal, in the order they are read."""
BATCH_PROBE = 4
"""Rows of the goal-pair batch that proves compute_reward vectorised."""


class UnsupportedEnvError(ValueError):
    """The env reference does not name a goal env this stack can serve; the message is the one line to print."""


@dataclass(frozen=True)
class EnvRef:
    """A registered env id and the module (``""``: none) to import before making it."""

    env_id: str
    module: str = ""

    @classmethod
    def parse(cls, text: str, module: str = "") -> EnvRef:
        """``ID`` or ``MODULE:ID``, with ``module`` (``--env-module``) as the module where the text names none."""
        if not isinstance(text, str) or not text.strip():
            raise UnsupportedEnvError(f"env_id {text!r} is empty")
        prefix, colon, env_id = text.rpartition(":")
        if colon and prefix and module and prefix != module:
            raise UnsupportedEnvError(f"env_id {text!r} names module {prefix!r}, env_module names {module!r}")
        return cls(env_id, prefix or module)

    def __str__(self) -> str:
        """``MODULE:ID``, or the bare id: the form every env-id option and parameter accepts."""
        return f"{self.module}:{self.env_id}" if self.module else self.env_id


def as_ref(env: str | EnvRef, module: str = "") -> EnvRef:
    return env if isinstance(env, EnvRef) else EnvRef.parse(env, module)


def supported_env_ids() -> list[str]:
    """The paper's registered ids (Fetch and ShadowHand block), sorted; any other registered goal env is served too."""
    return sorted(env_id for env_id in gym.registry if env_catalog.family_of(env_id) is not None)


def import_env_module(module: str) -> None:
    """Import ``module`` (it registers its envs); UnsupportedEnvError naming the import error."""
    if not module:
        return
    try:
        importlib.import_module(module)
    except Exception as error:  # ImportError, or whatever the module raised while it ran
        raise UnsupportedEnvError(
            f"env module {module!r} cannot be imported: {type(error).__name__}: {error}"
        ) from None


def _registered(ref: EnvRef) -> None:
    import_env_module(ref.module)
    if ref.env_id not in gym.registry:
        where = f" after importing {ref.module!r}" if ref.module else ""
        raise UnsupportedEnvError(
            f"env_id {ref.env_id!r} is not a supported goal environment; supported ids: "
            f"{', '.join(supported_env_ids())}, and any registered goal env (none is registered as "
            f"{ref.env_id!r}{where}: name the module that registers it with --env-module MODULE or MODULE:ID)"
        )


def make_env(
    env: str | EnvRef,
    max_episode_steps: int = 0,
    render_size: tuple[int, int] | None = None,
    *,
    module: str = "",
    **kwargs: Any,
) -> gym.Env[Any, Any]:
    """``gym.make`` exactly as a local replay would (same wrappers), after importing the module; then rules 1-8.

    ``max_episode_steps`` 0 keeps the registered limit. ``render_size`` ``(width, height)`` enables offscreen
    ``rgb_array`` rendering (which does not touch the physics state, so it does not affect determinism).
    Other keyword arguments go to ``gym.make``.
    """
    return _make(as_ref(env, module), max_episode_steps, render_size, kwargs)


def _make(
    ref: EnvRef, max_episode_steps: int, render_size: tuple[int, int] | None, kwargs: dict[str, Any]
) -> gym.Env[Any, Any]:
    _registered(ref)
    if max_episode_steps > 0:
        kwargs["max_episode_steps"] = max_episode_steps
    if render_size is not None:
        kwargs.update(render_mode="rgb_array", width=render_size[0], height=render_size[1])
    try:
        made = gym.make(ref.env_id, **kwargs)
    except Exception as error:
        raise UnsupportedEnvError(f"env_id {ref.env_id!r}: gym.make failed: {type(error).__name__}: {error}") from None
    try:
        check_goal_env(made)
    except UnsupportedEnvError as error:
        made.close()
        raise UnsupportedEnvError(f"env_id {ref.env_id!r} is not a goal environment: {error}") from None
    return made


def _box_shape(space: Any, what: str) -> tuple[int, ...]:
    if not isinstance(space, gym.spaces.Box):
        raise UnsupportedEnvError(f"{what} is {type(space).__name__}, not a Box")
    if len(space.shape) != 1:
        raise UnsupportedEnvError(f"{what} has shape {space.shape}, not a vector (1-D)")
    return tuple(space.shape)


def check_goal_env(env: gym.Env[Any, Any]) -> None:
    """Rules 4-8 of the module docstring on a made env, without stepping it."""
    space = env.observation_space
    if not isinstance(space, gym.spaces.Dict):
        raise UnsupportedEnvError(f"observation space is {type(space).__name__}, not a Dict of {', '.join(GOAL_KEYS)}")
    for key in GOAL_KEYS:
        if key not in space.spaces:
            raise UnsupportedEnvError(f"observation space has no {key!r}")
    shapes = {key: _box_shape(space[key], f"observation space's {key!r}") for key in GOAL_KEYS}
    if shapes["achieved_goal"] != shapes["desired_goal"]:
        raise UnsupportedEnvError(
            f"'achieved_goal' has shape {shapes['achieved_goal']}, 'desired_goal' {shapes['desired_goal']}"
        )
    action = env.action_space
    (action_size,) = _box_shape(action, "action space")
    low, high = np.asarray(action.low, np.float64), np.asarray(action.high, np.float64)  # type: ignore[attr-defined]
    if not (np.isfinite(low).all() and np.isfinite(high).all() and (low < high).all()):
        raise UnsupportedEnvError(f"action space bounds [{low}, {high}] are not finite intervals")
    if env.spec is None or env.spec.max_episode_steps is None:
        raise UnsupportedEnvError("env has no max_episode_steps (register it with one, or set max_episode_steps)")
    unwrapped = env.unwrapped
    compute_reward = getattr(unwrapped, "compute_reward", None)
    if not callable(compute_reward):
        raise UnsupportedEnvError("env has no compute_reward(achieved_goal, desired_goal, info)")
    goal_size = shapes["desired_goal"][0]
    batch = np.zeros((BATCH_PROBE, goal_size))
    try:
        reward = np.asarray(compute_reward(batch, batch + 1.0, {}))
    except Exception as error:
        raise UnsupportedEnvError(
            f"compute_reward is not vectorised: it raised {type(error).__name__}: {error} for a batch of {BATCH_PROBE}"
        ) from None
    if reward.shape != (BATCH_PROBE,):
        raise UnsupportedEnvError(
            f"compute_reward is not vectorised: it returned shape {reward.shape} for a batch of {BATCH_PROBE}"
        )
    env_id = env.spec.id
    try:
        env_catalog.action_names(env_id, unwrapped, action_size)
        env_catalog.reward_bounds(env_id, unwrapped, goal_size)
    except ValueError as error:
        raise UnsupportedEnvError(str(error)) from None


def success_of(info: Mapping[str, Any]) -> float:
    """The step's success signal, ``info["is_success"]`` or else ``info["success"]`` (0.0 if neither)."""
    for key in SUCCESS_KEYS:
        if key in info:
            return float(info[key])
    return 0.0


@functools.lru_cache(maxsize=32)
def _checked(ref: EnvRef) -> None:
    env = _make(ref, 0, None, {})  # not make_env: the throwaway env is none of the envs the process serves
    try:
        action: Any = env.action_space
        env.reset(seed=0)
        *_, info = env.step((np.asarray(action.low, np.float64) + np.asarray(action.high, np.float64)) / 2)
        if not any(key in info for key in SUCCESS_KEYS):
            raise UnsupportedEnvError(
                f"env_id {ref.env_id!r} is not a goal environment: info has no success signal after a step "
                f"(neither 'is_success' nor 'success'; it has {sorted(info)})"
            )
    finally:
        env.close()


def check_env_id(env: str | EnvRef, module: str = "") -> EnvRef:
    """The env reference if it names a goal env this stack serves (all rules, once per process), else
    UnsupportedEnvError. Makes, resets and steps a throwaway env; the envs that train are made apart."""
    ref = as_ref(env, module)
    _checked(ref)
    return ref


def segment_sizes(env: gym.Env[Any, Any]) -> SegmentSizes:
    """Sizes of a goal env's vectors: ``observation``, the goal (``desired_goal``, as long as ``achieved_goal``)
    and the action, as its spec announces them."""
    observation_space: Any = env.observation_space
    action_space: Any = env.action_space
    return SegmentSizes(
        observation=int(observation_space["observation"].shape[0]),
        goal=int(observation_space["desired_goal"].shape[0]),
        action=int(action_space.shape[0]),
    )


def default_sim_id(env_id: str) -> str:
    """``FetchPush-v4`` → ``fetch_push_0``; ``HandManipulateBlockRotateZ-v1`` → ``hand_manipulate_block_rotate_z_0``
    (a ``MODULE:`` prefix is left out)."""
    base = re.sub(r"[^A-Za-z0-9]", "", env_id.rpartition(":")[2].split("-")[0])
    snake = re.sub(r"(?<=[a-z0-9])(?=[A-Z])|(?<=[A-Z])(?=[A-Z][a-z])", "_", base).lower()
    return f"{snake}_0"[:63]
