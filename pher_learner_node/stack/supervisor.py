"""ROS-free process supervision for run_stack: start, watch, respawn and stop the node processes.

Each child runs in its own session (``start_new_session``), so its process group id is its pid and a
terminal's Ctrl-C reaches only run_stack, which then stops the children in order. Output goes to
``<log_dir>/<name>.log`` (appended to across respawns). A child whose spec allows it is respawned
after an unexpected exit, at most ``max_respawns`` times; its argv is rebuilt with the respawn count,
so a respawned sim gets fresh episode ids and seeds and a respawned learner resumes from its checkpoint.
Any other unexpected exit is a failure of the run, and so is an exit with
:attr:`~pher_msgs_py.exit_codes.ExitCode.CONFIG_ERROR`
(2, a bad parameter or input: a respawn would fail the same way), whatever the role; its event carries
the child's last error line from its log. Each child also asks the kernel for SIGTERM when the
supervisor dies (``PR_SET_PDEATHSIG``), and a :class:`~pher_learner_node.stack.guardian.Guardian` process
told of every child finishes the stop should the supervisor die first: SIGTERM, then after the child's
``stop_timeout_s`` SIGABRT, then SIGKILL. So even a SIGKILLed run_stack leaves no orphans, not even a
child hung with the GIL held, whose Python SIGTERM handler can never run.

:meth:`Supervisor.stop` sends SIGINT (the nodes' clean shutdown) to every child and waits up to each
child's ``stop_timeout_s``. A child still running then gets SIGABRT: the children run with
``PYTHONFAULTHANDLER=1`` (unless the user set it), so Python writes the stack of every thread into the
child's log before it dies, and the stop exit code is ``-SIGABRT`` (-6), which says "did not stop in time"
as distinct from a crash. Last, each child's whole process group is SIGKILLed, so no orphans remain.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

from pher_learner_node.stack.guardian import ABORT_GRACE_S, Guardian
from pher_msgs_py.exit_codes import ExitCode

ArgvFactory = Callable[[int], Sequence[str]]


class ChildRole(Enum):
    """What a child is; decides its respawn policy and stop order."""

    SIM = "sim"
    EVAL_SIM = "eval_sim"
    POLICY = "policy"
    LEARNER = "learner"
    RECORDER = "recorder"

    @property
    def respawnable(self) -> bool:
        """Sims and the policy are stateless; the learner resumes from its last checkpoint; the recorder appends a split."""
        return self in (ChildRole.SIM, ChildRole.EVAL_SIM, ChildRole.POLICY, ChildRole.LEARNER, ChildRole.RECORDER)


@dataclass(frozen=True)
class ChildSpec:
    """How to start one child; ``argv(respawns)`` is called at every (re)start."""

    name: str
    role: ChildRole
    argv: ArgvFactory
    stop_timeout_s: float = 10.0


@dataclass
class ChildState:
    spec: ChildSpec
    process: subprocess.Popen[bytes] | None = None
    respawns: int = 0
    exit_codes: list[int] = field(default_factory=list)
    pids: list[int] = field(default_factory=list)
    started_at: float = 0.0


class EventKind(Enum):
    RESPAWNED = "respawned"
    FAILED = "failed"


@dataclass(frozen=True)
class ChildEvent:
    kind: EventKind
    name: str
    exit_code: int
    respawns: int
    error_line: str = ""
    """For a FAILED event: the last line of the child's log that reads like an error (else its last line)."""


class Supervisor:
    """Starts every child, respawns the respawnable ones, stops them all; see the module docstring."""

    def __init__(
        self,
        specs: Sequence[ChildSpec],
        log_dir: Path,
        env: Mapping[str, str],
        max_respawns: int = 3,
        status_path: Path | None = None,
    ) -> None:
        names = [s.name for s in specs]
        if len(set(names)) != len(names):
            raise ValueError(f"child names must be unique, got {names}")
        if max_respawns < 0:
            raise ValueError(f"max_respawns must be >= 0, got {max_respawns}")
        self.children = {s.name: ChildState(s) for s in specs}
        self.log_dir = log_dir
        self.env = dict(env)
        self.env.setdefault("PYTHONFAULTHANDLER", "1")  # a stop-timeout SIGABRT dumps every thread's stack
        self.max_respawns = max_respawns
        self.status_path = status_path
        self.stopping = False
        self._guardian: Guardian | None = None

    def _start(self, state: ChildState) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        with open(self.log_dir / f"{state.spec.name}.log", "ab") as log:
            if state.respawns:
                log.write(f"\n===== respawn {state.respawns} =====\n".encode())
                log.flush()
            state.process = subprocess.Popen(
                list(state.spec.argv(state.respawns)),
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                env=self.env,
                start_new_session=True,
                preexec_fn=die_with_parent(os.getpid()),
            )
        state.pids.append(state.process.pid)
        state.started_at = time.monotonic()
        if self._guardian is None:
            self._guardian = Guardian(self.log_dir / "guardian.log", self.env)
        self._guardian.watch(state.process.pid, state.spec.stop_timeout_s)

    def start(self, names: Sequence[str] | None = None) -> None:
        for name in names if names is not None else list(self.children):
            self._start(self.children[name])
        self.write_status()

    def pid(self, name: str) -> int | None:
        process = self.children[name].process
        return process.pid if process is not None else None

    def poll(self) -> list[ChildEvent]:
        """Handle children that exited: respawn or report failure."""
        events: list[ChildEvent] = []
        if self.stopping:
            return events
        for state in self.children.values():
            process = state.process
            if process is None:
                continue
            code = process.poll()
            if code is None:
                continue
            state.exit_codes.append(code)
            _kill_group(process.pid)
            config_error = code == ExitCode.CONFIG_ERROR
            if state.spec.role.respawnable and state.respawns < self.max_respawns and not config_error:
                state.respawns += 1
                self._start(state)
                events.append(ChildEvent(EventKind.RESPAWNED, state.spec.name, code, state.respawns))
            else:
                state.process = None
                line = last_error_line(self.log_dir / f"{state.spec.name}.log")
                events.append(ChildEvent(EventKind.FAILED, state.spec.name, code, state.respawns, line))
        if events:
            self.write_status()
        return events

    def stop(self) -> dict[str, int | None]:
        """SIGINT every child (sims and policy first, then the rest), wait, SIGKILL the groups."""
        self.stopping = True
        order = sorted(self.children.values(), key=lambda s: s.spec.role is ChildRole.LEARNER)
        for state in order:
            if state.process is not None and state.process.poll() is None:
                _signal(state.process.pid, signal.SIGINT)
        codes: dict[str, int | None] = {}
        for state in order:
            process = state.process
            if process is None:
                codes[state.spec.name] = None
                continue
            try:
                codes[state.spec.name] = process.wait(timeout=state.spec.stop_timeout_s)
            except subprocess.TimeoutExpired:
                codes[state.spec.name] = _abort(process)
            _kill_group(process.pid)
            state.exit_codes.append(int(process.returncode))
        if self._guardian is not None:
            self._guardian.close()
        self.write_status(final=codes)
        return codes

    def status(self) -> dict[str, object]:
        return {
            name: {
                "role": state.spec.role.value,
                "pid": state.process.pid if state.process is not None else None,
                "pids": state.pids,
                "respawns": state.respawns,
                "exit_codes": state.exit_codes,
            }
            for name, state in self.children.items()
        }

    def write_status(self, final: Mapping[str, int | None] | None = None) -> None:
        if self.status_path is None:
            return
        document: dict[str, object] = {"children": self.status(), "max_respawns": self.max_respawns}
        if final is not None:
            document["stop_exit_codes"] = dict(final)
        temporary = self.status_path.with_name(f".{self.status_path.name}.tmp")
        temporary.write_text(json.dumps(document, indent=2))
        temporary.replace(self.status_path)

    @property
    def respawns(self) -> int:
        return sum(state.respawns for state in self.children.values())


def last_error_line(log: Path, tail_bytes: int = 16384) -> str:
    """The last line of ``log`` containing "error" (any case), else its last non-empty line; "" if none."""
    try:
        with open(log, "rb") as handle:
            handle.seek(max(0, handle.seek(0, os.SEEK_END) - tail_bytes))
            lines = [line.strip() for line in handle.read().decode(errors="replace").splitlines() if line.strip()]
    except OSError:
        return ""
    errors = [line for line in lines if "error" in line.lower()]
    return (errors or lines or [""])[-1]


def die_with_parent(parent_pid: int) -> Callable[[], None]:
    """A ``preexec_fn``: the child gets SIGTERM when ``parent_pid`` (the process starting it) dies, even by SIGKILL.

    ``prctl(PR_SET_PDEATHSIG)`` only covers a parent that dies after the call. A parent killed between the fork
    and the call (while the child runs this function) leaves a child that would exec and live on as an orphan,
    so after the call the child checks that its parent is still ``parent_pid`` and otherwise exits at once with
    the status of a SIGTERM (143), before the exec. Not Linux: nothing (the parent's own stop still reaches
    its children)."""
    try:
        import ctypes  # in the parent: the child runs no import between its fork and the prctl

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
    except OSError:
        libc = None

    def preexec() -> None:
        if libc is None:
            return
        try:
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
        except AttributeError:
            return
        if os.getppid() != parent_pid:
            os._exit(128 + signal.SIGTERM)

    return preexec


PR_SET_PDEATHSIG = 1


def _signal(pid: int, sig: int) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, sig)


def _abort(process: subprocess.Popen[bytes]) -> int:
    """SIGABRT a child that ignored SIGINT (its fault handler logs every thread's stack), then SIGKILL it."""
    _signal(process.pid, signal.SIGABRT)
    try:
        return process.wait(timeout=ABORT_GRACE_S)
    except subprocess.TimeoutExpired:
        _kill_group(process.pid)
        return process.wait(timeout=10.0)


def _kill_group(pid: int) -> None:
    """SIGKILL what is left of the child's process group (the child itself and anything it started)."""
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pid, signal.SIGKILL)
