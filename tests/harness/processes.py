"""Start ROS 2 nodes as real subprocesses, wait until they are discovered, and always stop them by pid."""

from __future__ import annotations

import contextlib
import itertools
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from rclpy.node import Node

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


def spin_until(node: Node, predicate: Callable[[], bool], timeout: float) -> bool:
    """Spin ``node`` until ``predicate()`` holds or ``timeout`` seconds pass; returns the predicate's last value."""
    executor = executor_for(node)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        executor.spin_once(timeout_sec=0.02)  # type: ignore[attr-defined]
    return predicate()


def spin_for(node: Node, seconds: float) -> None:
    """Spin ``node`` for ``seconds`` (to collect whatever arrives)."""
    spin_until(node, lambda: False, seconds)


def wait_for_publishers(
    node: Node, topics: Sequence[str], timeout: float, processes: Sequence[NodeProcess] = ()
) -> None:
    """Block until every topic has a publisher in the graph; raise with the processes' logs if not."""
    deadline = time.monotonic() + timeout
    missing = list(topics)
    while time.monotonic() < deadline:
        missing = [t for t in topics if node.count_publishers(t) == 0]
        if not missing:
            return
        dead = [p for p in processes if p.returncode is not None]
        if dead:
            raise RuntimeError(
                f"{dead[0].name} exited with {dead[0].returncode} before {missing} appeared:\n{dead[0].log()}"
            )
        time.sleep(0.05)
    logs = "\n".join(f"--- {p.name}\n{p.log()[-3000:]}" for p in processes)
    raise TimeoutError(f"no publisher for {missing} after {timeout}s\n{logs}")
