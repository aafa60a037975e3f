"""train_local's training rollouts, in process or in a child process (``train.overlap_updates``).

:class:`Rollouts` owns what a training rollout uses: the :class:`~pher_learner_node.training.rollout.LockstepEnvs`,
an :class:`~pher_learner_node.agent.policy.ActorPolicy` and the exploration RNG. Both classes here
have one interface: ``start(actor, rounds, ...)`` hands over the actor's tensors and asks for
``rounds`` rounds of ``num_envs`` lockstep episodes; ``finish()`` returns them as ``[(episodes,
mean final success)]``, one pair per round. :class:`Rollouts` does the work in ``finish`` (the
sequential loop); :class:`RolloutProcess` runs the same :class:`Rollouts` in a spawned child
process, so that the caller's gradient updates run between ``start`` and ``finish`` on another core.
(Threads do not do it: measured, 40 fused bf16 updates took 0.44 s alone and 0.88 s beside a
rollout thread, whose envs and policy hold the GIL most of the time.)

The child gets the same seeds and RNG as the in-process object and the same actor tensors at the
same points, so the episodes are the same bit for bit. ``state()`` / ``load_state()`` give the
exploration RNG and the envs' state for checkpoints (the format the trainer wrote before).
Messages are the worker's own (numpy arrays, dicts) between this process and its child; nothing
from a user or a topic is unpickled. The child is a :class:`~pher_learner_node.training.child_process.RequestChild`:
it exits when its pipe closes, so it does not outlive the trainer, even one killed by SIGKILL.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
import numpy.typing as npt
import torch

from pher_learner_node.agent.policy import ActorPolicy
from pher_learner_node.config import ExplorationConfig, NetworkConfig
from pher_learner_node.episode import Episode
from pher_learner_node.training.child_process import RequestChild
from pher_learner_node.training.rollout import LockstepEnvs, TaskInfo

Round = tuple[list[Episode], float, list[tuple[int, str]]]
"""One lockstep round: its episodes (but those of envs that failed), their mean final ``is_success`` (NaN if every
env failed), and the failed envs as ``(seed, why)``."""
ActorTensors = Mapping[str, npt.NDArray[np.generic]]


class RolloutWorkerError(RuntimeError):
    """The rollout process failed; the message carries its traceback."""


@dataclass(frozen=True)
class RolloutSpec:
    """What a :class:`Rollouts` is built from (picklable: it travels to the child)."""

    env_id: str
    seeds: tuple[int, ...]
    """One reset seed per lockstep env."""
    network: NetworkConfig
    exploration: ExplorationConfig
    observation_clip: float
    rng_seed: tuple[int, ...]
    """``np.random.default_rng`` seed of the exploration noise."""
    torch_threads: int
    env_processes: int = 1
    """Processes that step the envs (``train.env_processes``)."""


class Rollouts:
    """Training rollouts in this process (see the module docstring)."""

    def __init__(self, spec: RolloutSpec) -> None:
        self.envs = LockstepEnvs(spec.env_id, list(spec.seeds), spec.env_processes)
        self.policy = ActorPolicy(spec.network, self.envs.info.dims, spec.exploration, spec.observation_clip)
        self.rng = np.random.default_rng(list(spec.rng_seed))
        self._pending: tuple[ActorTensors | None, int, bool, bool] | None = None

    @property
    def info(self) -> TaskInfo:
        """The envs' dims, episode length and ``compute_reward`` (in process only: a child's
        ``compute_reward`` is a method of its env and stays there; the caller builds its own)."""
        return self.envs.info

    @property
    def in_flight(self) -> bool:
        """Between ``start`` and ``finish``."""
        return self._pending is not None

    def start(
        self, actor: ActorTensors | None, rounds: int, explore: bool = True, random_actions: bool = False
    ) -> None:
        """Ask for ``rounds`` rounds with ``actor`` (None: the actor already loaded)."""
        if self._pending is not None:
            raise RuntimeError("start() twice without finish()")
        self._pending = (actor, rounds, explore, random_actions)

    def finish(self) -> list[Round]:
        if self._pending is None:
            raise RuntimeError("finish() without start()")
        actor, rounds, explore, random_actions = self._pending
        self._pending = None
        return self.collect(actor, rounds, explore, random_actions)

    def collect(self, actor: ActorTensors | None, rounds: int, explore: bool, random_actions: bool) -> list[Round]:
        if actor is not None:
            self.policy.load_tensors(actor)

        def act(observation: np.ndarray, goal: np.ndarray) -> np.ndarray:
            if random_actions:
                return self.policy.random_actions(observation.shape[0], self.rng)
            return self.policy.act(observation, goal, explore=explore, rng=self.rng)

        collected: list[Round] = []
        for _ in range(rounds):
            episodes, success = self.envs.run(act)
            mean = float(success.mean()) if success.size else math.nan
            collected.append((list(episodes), mean, list(self.envs.last_failures)))
        return collected

    def state(self) -> dict[str, Any]:
        """The exploration RNG and the envs (between rounds)."""
        return {"rollout_rng": self.rng.bit_generator.state, "envs": self.envs.state()}

    def load_state(self, state: Mapping[str, Any]) -> None:
        self.rng.bit_generator.state = state["rollout_rng"]
        self.envs.load_state(state["envs"])

    def close(self) -> None:
        self.envs.close()


def _build(spec: RolloutSpec) -> Rollouts:
    """The child's :class:`Rollouts`, with the spec's torch thread count."""
    torch.set_num_threads(spec.torch_threads)
    return Rollouts(spec)


def _commands(rollouts: Rollouts) -> Mapping[str, Callable[..., object]]:
    return {"collect": rollouts.collect, "state": rollouts.state, "load_state": rollouts.load_state}


class RolloutProcess:
    """:class:`Rollouts` in a spawned child process (a :class:`~pher_learner_node.training.child_process.RequestChild`);
    ``start`` returns at once."""

    def __init__(self, spec: RolloutSpec) -> None:
        self._child = RequestChild(partial(_build, spec), _commands, "pher_rollouts", RolloutWorkerError,
                                   "the rollout process")  # fmt: skip

    @property
    def in_flight(self) -> bool:
        """Between ``start`` and ``finish`` (the child is collecting)."""
        return self._child.pending

    @property
    def pid(self) -> int | None:
        return self._child.pid

    @property
    def alive(self) -> bool:
        return self._child.alive

    def start(
        self, actor: ActorTensors | None, rounds: int, explore: bool = True, random_actions: bool = False
    ) -> None:
        if self._child.pending:
            raise RuntimeError("start() twice without finish()")
        # request() pickles at once: the child gets the tensors as they are now, whatever the caller does next
        self._child.request("collect", None if actor is None else dict(actor), rounds, explore, random_actions)

    def finish(self) -> list[Round]:
        if not self._child.pending:
            raise RuntimeError("finish() without start()")
        collected: list[Round] = self._child.reply()
        return collected

    def state(self) -> dict[str, Any]:
        state: dict[str, Any] = self._child.call("state")
        return state

    def load_state(self, state: Mapping[str, Any]) -> None:
        self._child.call("load_state", dict(state))

    def close(self) -> None:
        self._child.close()
