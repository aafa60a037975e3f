"""A share of the lockstep envs stepped in a worker process (``train.env_processes``).

:class:`~pher_learner_node.rollout.LockstepEnvs` with ``processes = P`` keeps the first share of its
envs in the caller's process and gives each other share to an :class:`EnvWorker`: a spawned child
that builds a :class:`~pher_learner_node.rollout.LocalEnvs` over the same seeds and answers one
request at a time. ``start_step(action)`` only sends the share's actions, so the child steps its
envs while the caller steps its own; ``finish()`` waits for the child's arrays. A lockstep step
then takes about ``max(share step) + one pipe round trip`` instead of the sum of all env steps.

Each env is the same gymnasium env with the same seed and RNG as in process, so episodes and
``state()`` are the same bit for bit. Messages are this module's own (numpy arrays, lists, dicts)
between the trainer and its child; nothing from a user or a topic is unpickled. The child exits
when its pipe closes, so it does not outlive the trainer, even one killed by SIGKILL; a child that
dies is reported as an :class:`EnvWorkerError` naming its seeds and exit code, and its traceback
where it raised one.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import traceback
from collections.abc import Mapping, Sequence
from multiprocessing.connection import Connection
from typing import Any

import numpy as np
import numpy.typing as npt

START_TIMEOUT_S = 120.0
"""How long a new worker may take to build its envs before it is reported as failed."""


class EnvWorkerError(RuntimeError):
    """An env worker failed or died; the message names its seeds (and carries its traceback)."""


def _serve(connection: Connection, env_id: str, seeds: list[int]) -> None:
    """The child: build the envs, then answer ``(command, *arguments)`` until "close" or EOF."""
    from pher_learner_node.rollout import LocalEnvs

    try:
        envs = LocalEnvs(env_id, seeds)
    except Exception:
        connection.send(("error", traceback.format_exc()))
        return
    connection.send(("ok", None))
    try:
        while True:
            try:
                command, *arguments = connection.recv()
            except EOFError:
                return  # the trainer is gone
            if command == "close":
                return
            try:
                if command == "reset":
                    reply: Any = envs.reset()
                elif command == "step":
                    reply = envs.step(arguments[0])
                elif command == "state":
                    reply = envs.state()
                elif command == "load_state":
                    envs.load_state(arguments[0], arguments[1])
                    reply = None
                else:
                    raise ValueError(f"unknown env worker command {command!r}")
            except Exception:
                connection.send(("error", traceback.format_exc()))
                continue
            connection.send(("ok", reply))
    finally:
        envs.close()


class EnvWorker:
    """The envs of ``seeds`` in a spawned child process (see the module docstring)."""

    def __init__(self, env_id: str, seeds: Sequence[int]) -> None:
        self.seeds = [int(seed) for seed in seeds]
        context = multiprocessing.get_context("spawn")
        self._connection, child = context.Pipe()
        self._process = context.Process(
            target=_serve, args=(child, env_id, self.seeds), name=f"env-worker-{self.seeds[0]}", daemon=True
        )
        self._process.start()
        child.close()
        self._pending = False
        if not self._connection.poll(START_TIMEOUT_S):
            self.close()
            raise EnvWorkerError(f"env worker for seeds {self.seeds} built no envs in {START_TIMEOUT_S:.0f} s")
        try:
            self._receive()
        except EnvWorkerError:
            self.close()
            raise

    def __len__(self) -> int:
        return len(self.seeds)

    @property
    def pid(self) -> int | None:
        return self._process.pid

    def _send(self, *message: object) -> None:
        if self._pending:
            raise RuntimeError("an env worker request is already in flight: finish() it first")
        try:
            self._connection.send(message)
        except (BrokenPipeError, OSError) as error:
            raise self._died() from error
        self._pending = True

    def _receive(self) -> Any:
        self._pending = False
        try:
            status, payload = self._connection.recv()
        except (EOFError, OSError) as error:
            raise self._died() from error
        if status != "ok":
            raise EnvWorkerError(f"env worker for seeds {self.seeds} failed:\n{payload}")
        return payload

    def _died(self) -> EnvWorkerError:
        self._process.join(timeout=5.0)
        return EnvWorkerError(f"env worker for seeds {self.seeds} died (exit code {self._process.exitcode})")

    def start_reset(self) -> None:
        self._send("reset")

    def start_step(self, action: npt.NDArray[np.float64]) -> None:
        self._send("step", np.ascontiguousarray(action, dtype=np.float64))

    def finish(self) -> tuple[npt.NDArray[np.float64], ...]:
        if not self._pending:
            raise RuntimeError("finish() without start_*()")
        result: tuple[npt.NDArray[np.float64], ...] = self._receive()
        return result

    def state(self) -> list[dict[str, object]]:
        self._send("state")
        states: list[dict[str, object]] = self._receive()
        return states

    def load_state(self, states: Sequence[Mapping[str, Any]], seeded: bool) -> None:
        self._send("load_state", [dict(state) for state in states], seeded)
        self._receive()

    def close(self) -> None:
        """Ask the child to exit (it also exits when the pipe closes); kill it if it does not."""
        if self._process.is_alive():
            with contextlib.suppress(BrokenPipeError, OSError):
                self._connection.send(("close",))
            self._process.join(timeout=5.0)
            if self._process.is_alive():
                self._process.kill()
                self._process.join(timeout=5.0)
        self._connection.close()
