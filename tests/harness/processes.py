"""Start ROS 2 nodes as real subprocesses, wait until they are discovered, and always stop them by pid."""

from __future__ import annotations

import contextlib
import itertools
import os
import signal
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from rclpy.node import Node

from tests.harness.waiting import spin_until, wait_for

__all__ = [
    "MARKER",
    "NodeProcess",
    "alive",
    "executor_for",
    "marked_processes",
    "release_executor",
    "spin_until",
    "wait_for_publishers",
]

MARKER = "PHER_TEST_PROCESS"
"""An environment variable every NodeProcess gets, with a value of its own; its descendants inherit it."""
_markers = itertools.count()


def alive(pid: int) -> bool:
    """True while ``pid`` exists and is not a zombie (the state field of /proc/<pid>/stat, after the name)."""
    try:
        with open(f"/proc/{pid}/stat") as handle:
            return handle.read().rsplit(")", 1)[-1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError):
        return False


def marked_processes(value: str) -> list[int]:
    """Pids of the live processes whose environment has ``PHER_TEST_PROCESS=value``."""
    needle = f"{MARKER}={value}".encode()
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        try:
            with open(f"/proc/{entry}/environ", "rb") as handle:
                variables = handle.read().split(b"\0")
        except OSError:
            continue
        if needle in variables:
            found.append(int(entry))
    return found


class NodeProcess:
    """A node process whose stdout+stderr go to a log file; stop() is idempotent.

    stop() also SIGKILLs every process that still carries this one's marker, wherever it went: run_stack's
    children run in sessions of their own, so a killpg of run_stack does not reach them, and a test that
    SIGKILLs run_stack must not leave a node running into the next test on the same ROS domain id.
    """

    def __init__(self, args: Sequence[str], name: str, log_dir: Path, env: dict[str, str] | None = None) -> None:
        self.args = list(args)
        self.name = name
        self.log_path = log_dir / f"{name}.log"
        self._log = open(self.log_path, "wb")  # noqa: SIM115 - closed in stop()
        self.marker = f"{os.getpid()}-{next(_markers)}"
        environment = dict(env if env is not None else os.environ)
        environment[MARKER] = self.marker
        self.process = subprocess.Popen(
            self.args,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=environment,
            start_new_session=True,
        )
        self.pid = self.process.pid
        self.leftovers: list[int] = []
        """What stop() found still running under this process's marker (and killed)."""

    @classmethod
    def python_module(
        cls, module: str, ros_args: Sequence[str], name: str, log_dir: Path, **kwargs: object
    ) -> NodeProcess:
        return cls([sys.executable, "-m", module, *ros_args], name, log_dir, **kwargs)  # type: ignore[arg-type]

    @property
    def returncode(self) -> int | None:
        return self.process.poll()

    def log(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")

    def send(self, sig: int) -> None:
        if self.process.poll() is None:
            os.kill(self.pid, sig)

    def wait(self, timeout: float) -> int:
        return self.process.wait(timeout=timeout)

    def stop(self, sig: int = signal.SIGINT, timeout: float = 5.0) -> int:
        """Send ``sig`` to the pid, wait, then SIGKILL the whole process group if it is still alive."""
        try:
            if self.process.poll() is None:
                os.kill(self.pid, sig)
                try:
                    self.process.wait(timeout=timeout)
                except subprocess.TimeoutExpired:
                    os.killpg(self.pid, signal.SIGKILL)
                    self.process.wait(timeout=5.0)
        finally:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.pid, signal.SIGKILL)  # children of the node, if any
            self.leftovers = marked_processes(self.marker)
            for pid in self.leftovers:  # descendants in sessions of their own (run_stack's nodes)
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.kill(pid, signal.SIGKILL)
            self._log.close()
        return self.process.returncode


_executors: dict[int, object] = {}


def executor_for(node: Node) -> object:
    """One SingleThreadedExecutor per test node, bound to the node's own context."""
    from rclpy.executors import SingleThreadedExecutor

    key = id(node)
    if key not in _executors:
        executor = SingleThreadedExecutor(context=node.context)
        executor.add_node(node)
        _executors[key] = executor
    return _executors[key]


def release_executor(node: Node) -> None:
    executor = _executors.pop(id(node), None)
    if executor is not None:
        executor.shutdown()  # type: ignore[attr-defined]


def wait_for_publishers(
    node: Node, topics: Sequence[str], timeout: float, processes: Sequence[NodeProcess] = ()
) -> None:
    """Block until every topic has a publisher in ``node``'s graph; fail with the processes' logs if not."""

    def missing() -> list[str]:
        return [t for t in topics if node.count_publishers(t) == 0]

    wait_for(
        lambda: not missing(),
        timeout,
        "a publisher on every one of " + ", ".join(topics),
        describe=lambda: f"missing {missing()}\n" + "\n".join(f"--- {p.name}\n{p.log()[-3000:]}" for p in processes),
        processes=processes,
    )
