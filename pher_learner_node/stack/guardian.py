"""The stop that outlives run_stack: a small process that finishes the stop when the supervisor dies first.

Why it exists. When run_stack is SIGKILLed (or its host's session ends), its children get SIGTERM from
``PR_SET_PDEATHSIG`` and nothing else: there is no supervisor left to escalate. A child whose Python signal
handler cannot run never acts on that SIGTERM. That happens: an rclpy call can hang in Fast DDS on a futex
while it holds the GIL (the deadlock :mod:`pher_msgs_py.teardown` describes), and then no Python code runs
in that process again. Such an orphan was seen still publishing minutes after its run_stack was gone, on
a domain id the next run then reused, so that run heard a sim that was not its own.

What it does. :class:`Guardian` (the supervisor's side) starts ``python -m pher_learner_node.stack.guardian``
in its own session, so neither a terminal's Ctrl-C nor a ``killpg`` of run_stack reaches it, with a pipe
on its stdin. The supervisor writes one line per child it starts, ``"<pid> <stop_timeout_s> <start>"``,
``start`` being the child's start time from ``/proc/<pid>/stat`` (clock ticks since boot), read before the
supervisor reaps it, so while the pid still names that child. The guardian only reads. At end of file it looks at which of those children are still running:

* none (run_stack stopped them and closed the pipe, the normal end): it exits at once, silently;
* some (run_stack died, and the kernel closed the pipe): it does what :meth:`Supervisor.stop` would have
  done. It sends SIGTERM to each (harmless after the kernel's own) and waits up to that child's
  ``stop_timeout_s``, so a learner still writes its checkpoint and a recorder closes its split. A child
  still running then gets SIGABRT: faulthandler, which needs no GIL, writes every thread's stack to the
  child's log and the process dies. After :data:`ABORT_GRACE_S` more, its process group is SIGKILLed.

Each step is one line in the guardian's log (``<log_dir>/guardian.log``). A child is held as a pidfd
(Linux >= 5.3) whose process has the start time of the line, so a pid that a dead child left and another
process took before the guardian read the line is never signalled; without pidfds it falls back to the pid.
"""

from __future__ import annotations

import contextlib
import os
import select
import signal
import subprocess
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO

ABORT_GRACE_S = 5.0
"""Seconds between a child's SIGABRT and the SIGKILL of its process group, here and in the supervisor."""
POLL_S = 0.05


@dataclass
class Watched:
    """One child the guardian may have to stop: its pid, a pidfd where the kernel has them, its timeout."""

    pid: int
    stop_timeout_s: float
    pidfd: int | None

    @classmethod
    def open(cls, pid: int, stop_timeout_s: float, start: int = 0) -> Watched | None:
        """None if the process is gone, or if ``pid`` now names a process with another start time
        (``start`` 0: not checked)."""
        try:
            pidfd = os.pidfd_open(pid)
        except ProcessLookupError:
            return None
        except (AttributeError, OSError):
            return cls(pid, stop_timeout_s, None)  # no pidfds here: the pid itself
        if start and start_ticks(pid) != start:  # checked after the pidfd pins the process
            os.close(pidfd)
            return None
        return cls(pid, stop_timeout_s, pidfd)

    def alive(self) -> bool:
        if self.pidfd is not None:
            return not select.select([self.pidfd], [], [], 0)[0]  # a pidfd turns readable when its process exits
        try:
            os.kill(self.pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True

    def signal(self, sig: int) -> None:
        with contextlib.suppress(ProcessLookupError):
            if self.pidfd is not None:
                signal.pidfd_send_signal(self.pidfd, sig)
            else:
                os.kill(self.pid, sig)

    def kill_group(self) -> None:
        """SIGKILL the child's process group (its pgid is its pid: the supervisor starts it in a new session)."""
        if self.alive():  # a live leader keeps its pgid from being reused
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.pid, signal.SIGKILL)


def start_ticks(pid: int) -> int:
    """The process's start time, clock ticks after boot (field 22 of ``/proc/<pid>/stat``); 0 if unknown."""
    try:
        with open(f"/proc/{pid}/stat") as handle:
            return int(handle.read().rsplit(")", 1)[1].split()[19])
    except (OSError, IndexError, ValueError):
        return 0


def parse_line(line: str) -> tuple[int, float, int]:
    """``"<pid> <stop_timeout_s> <start>"`` -> ``(pid, stop_timeout_s, start)``; ValueError for anything else."""
    fields = line.split()
    if len(fields) != 3:
        raise ValueError(f"expected '<pid> <stop_timeout_s> <start>', got {line!r}")
    pid, timeout, start = int(fields[0]), float(fields[1]), int(fields[2])
    if pid <= 0 or not timeout >= 0 or start < 0:
        raise ValueError(f"bad pid, timeout or start in {line!r}")
    return pid, timeout, start


def finish_stop(children: list[Watched], log: IO[str]) -> int:
    """Stop the children that are still running as :meth:`Supervisor.stop` would; returns how many were."""
    running = [child for child in children if child.alive()]
    count = len(running)
    if not running:
        return 0
    print(f"guardian: the supervisor is gone and {len(running)} children still run "
          f"(pids {[child.pid for child in running]}): SIGTERM", file=log, flush=True)  # fmt: skip
    start = time.monotonic()
    for child in running:
        child.signal(signal.SIGTERM)
    aborted: list[tuple[Watched, float]] = []
    while running:
        now = time.monotonic()
        for child in list(running):
            if not child.alive():
                running.remove(child)
            elif now - start >= child.stop_timeout_s:
                print(f"guardian: pid {child.pid} still runs {child.stop_timeout_s:g} s after SIGTERM: SIGABRT",
                      file=log, flush=True)  # fmt: skip
                child.signal(signal.SIGABRT)
                running.remove(child)
                aborted.append((child, now))
        time.sleep(POLL_S)
    for child, when in aborted:
        while child.alive() and time.monotonic() - when < ABORT_GRACE_S:
            time.sleep(POLL_S)
        if child.alive():
            print(f"guardian: pid {child.pid} survived SIGABRT: SIGKILL to its process group", file=log, flush=True)
            child.kill_group()
    print(f"guardian: done in {time.monotonic() - start:.1f} s", file=log, flush=True)
    return count


def main() -> int:
    """Read watch lines from stdin until end of file, then finish the stop (see the module docstring)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # only end of file ends a guardian
    children: list[Watched] = []
    for line in sys.stdin:
        try:
            pid, timeout, start = parse_line(line)
        except ValueError as error:
            print(f"guardian: error: {error}", file=sys.stderr, flush=True)
            continue
        watched = Watched.open(pid, timeout, start)
        if watched is not None:
            children = [child for child in children if child.alive()] + [watched]
    finish_stop(children, sys.stdout)
    return 0


class Guardian:
    """The supervisor's end: starts the guardian process and tells it about every child it starts."""

    def __init__(self, log_path: Path, env: Mapping[str, str]) -> None:
        log_path.parent.mkdir(parents=True, exist_ok=True)
        with open(log_path, "ab") as log:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "pher_learner_node.stack.guardian"],
                stdin=subprocess.PIPE,
                stdout=log,
                stderr=subprocess.STDOUT,
                env=dict(env),
                start_new_session=True,
            )
        assert self.process.stdin is not None
        self._pipe = self.process.stdin

    def watch(self, pid: int, stop_timeout_s: float) -> None:
        """Have the guardian stop ``pid`` (within ``stop_timeout_s`` + grace) should the supervisor die.

        Call it before reaping ``pid`` (before any ``wait``/``poll`` that could see it exit), so that
        ``pid`` still names the child when its start time is read."""
        with contextlib.suppress(BrokenPipeError, ValueError):
            self._pipe.write(f"{pid} {stop_timeout_s} {start_ticks(pid)}\n".encode())
            self._pipe.flush()

    def close(self, timeout_s: float = 5.0) -> None:
        """The normal end: every child is stopped; the guardian sees end of file and exits."""
        with contextlib.suppress(BrokenPipeError, ValueError):
            self._pipe.close()
        try:
            self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()


if __name__ == "__main__":
    sys.exit(main())
