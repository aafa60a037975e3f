"""A share of the lockstep envs stepped in a worker process (``train.env_processes``).

:class:`~pher_learner_node.training.rollout.LockstepEnvs` with ``processes = P`` keeps the first share of its
envs in the caller's process and gives each other share to an :class:`EnvWorker`: a spawned child
that builds the share's envs with the builder it is given (``LocalEnvs`` of
:mod:`~pher_learner_node.training.rollout`, which imports this module) over the same seeds and answers one
request at a time. ``start_step(action)`` only sends the share's actions, so the child steps its
envs while the caller steps its own; ``finish()`` waits for the child's arrays. A lockstep step
then takes about ``max(share step) + one pipe round trip`` instead of the sum of all env steps.

Each env is the same gymnasium env with the same seed and RNG as in process, so episodes and
``state()`` are the same bit for bit. The child is a :class:`~pher_learner_node.training.child_process.RequestChild`:
it exits when its pipe closes, so it does not outlive the trainer, even one killed by SIGKILL; a
child that dies is reported as an :class:`EnvWorkerError` naming its seeds and exit code, and its
traceback where it raised one.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from functools import partial
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from pher_learner_node.training.child_process import RequestChild

START_TIMEOUT_S = 120.0
"""How long a new worker may take to build its envs before it is reported as failed."""


class EnvWorkerError(RuntimeError):
    """An env worker failed or died; the message names its seeds (and carries its traceback)."""


class WorkerEnvs(Protocol):
    """What the child serves of its envs (``rollout.LocalEnvs``)."""

    def reset(self) -> Any: ...

    def step(self, action: npt.NDArray[np.float64]) -> Any: ...

    def state(self) -> list[dict[str, object]]: ...

    def load_state(self, states: Sequence[Mapping[str, Any]], seeded: bool) -> None: ...

    def failures_of_episode(self) -> list[str | None]: ...

    def close(self) -> None: ...


EnvsBuilder = Callable[[str, list[int]], WorkerEnvs]
"""``build(env_id, seeds)`` → the share's envs; a picklable callable (a module-level class or function), since
the child is spawned."""


def _build(build: EnvsBuilder, env_id: str, seeds: list[int]) -> WorkerEnvs:
    """In the child: the share's envs."""
    return build(env_id, seeds)


def _commands(envs: WorkerEnvs) -> Mapping[str, Callable[..., object]]:
    """In the child: the requests an :class:`EnvWorker` sends, by name."""
    return {"reset": envs.reset, "step": envs.step, "state": envs.state, "load_state": envs.load_state,
            "failures_of_episode": envs.failures_of_episode}  # fmt: skip


class EnvWorker:
    """The envs of ``seeds`` in a spawned child process (see the module docstring)."""

    def __init__(self, build: EnvsBuilder, env_id: str, seeds: Sequence[int]) -> None:
        self.seeds = [int(seed) for seed in seeds]
        label = f"env worker for seeds {self.seeds}"
        self._child = RequestChild(partial(_build, build, env_id, self.seeds), _commands, f"env-worker-{self.seeds[0]}",
                                   EnvWorkerError, label, START_TIMEOUT_S)  # fmt: skip

    def __len__(self) -> int:
        return len(self.seeds)

    @property
    def pid(self) -> int | None:
        return self._child.pid

    def start_reset(self) -> None:
        self._child.request("reset")

    def start_step(self, action: npt.NDArray[np.float64]) -> None:
        self._child.request("step", np.ascontiguousarray(action, dtype=np.float64))

    def finish(self) -> tuple[npt.NDArray[np.float64], ...]:
        result: tuple[npt.NDArray[np.float64], ...] = self._child.reply()
        return result

    def failures_of_episode(self) -> list[str | None]:
        failures: list[str | None] = self._child.call("failures_of_episode")
        return failures

    def state(self) -> list[dict[str, object]]:
        states: list[dict[str, object]] = self._child.call("state")
        return states

    def load_state(self, states: Sequence[Mapping[str, Any]], seeded: bool) -> None:
        self._child.call("load_state", [dict(state) for state in states], seeded)

    def close(self) -> None:
        """Ask the child to exit (it also exits when the pipe closes); kill it if it does not."""
        self._child.close()
