"""The guardian finishes a stop the supervisor could not: real child processes, one hung with the GIL held."""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pher_learner_node.stack.guardian import ABORT_GRACE_S, Watched, finish_stop, parse_line, start_ticks
from tests.harness.processes import alive
from tests.harness.waiting import wait_for
from tests.pher_learner_node.stack.test_supervisor import supervise_in_a_process

# Installs a Python SIGTERM handler, as every node does, then blocks on a futex with the GIL held
# (ctypes.PyDLL keeps the GIL across the call; relocking a normal pthread mutex never returns): the
# C-level handler notes the signal, but the Python handler never runs. This is the hang of the orphaned sim.
HUNG_WITH_GIL = (
    "import ctypes, signal, sys\n"
    "signal.signal(signal.SIGTERM, lambda *a: sys.exit(0))\n"
    "print('up', flush=True)\n"
    "libc = ctypes.PyDLL(None)\n"
    "mutex = ctypes.create_string_buffer(64)\n"
    "libc.pthread_mutex_lock(mutex)\n"
    "libc.pthread_mutex_lock(mutex)\n"
)
POLITE = "import signal, sys, time; signal.signal(signal.SIGTERM, lambda *a: sys.exit(0)); print('up', flush=True); time.sleep(60)"
DEAF = (
    "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); signal.signal(signal.SIGABRT, signal.SIG_IGN); "
    "print('up', flush=True); time.sleep(60)"
)


def start(code: str) -> subprocess.Popen[bytes]:
    process = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, start_new_session=True)
    assert process.stdout is not None and process.stdout.readline() == b"up\n"
    return process


def wait_until_hung(pid: int, timeout_s: float = 20.0) -> None:
    """Until the HUNG_WITH_GIL child's main thread sleeps in the futex: its "up" comes before the lock, and
    a SIGTERM in between runs its Python handler (a clean exit; a CI run once hit that window)."""
    wait_for(lambda: "futex" in _text(Path(f"/proc/{pid}/wchan")), timeout_s, f"pid {pid} blocks on its futex")


def test_parse_line_accepts_pid_timeout_and_start_and_rejects_the_rest() -> None:
    assert parse_line("123 10.0 4567\n") == (123, 10.0, 4567)
    for bad in ("", "123", "123 1", "123 1 2 3", "x 1 2", "0 1 2", "5 -1 2", "5 nan 2", "5 1 -2", "5 1 x"):
        with pytest.raises(ValueError):
            parse_line(bad)


def test_a_pid_that_now_names_another_process_is_not_watched() -> None:
    """A line read after its child died and its pid went to another process must not make the guardian
    signal that process: the start time in the line must match."""
    process = start(POLITE)
    try:
        ticks = start_ticks(process.pid)
        assert ticks > 0
        assert Watched.open(process.pid, 1.0, ticks) is not None
        assert Watched.open(process.pid, 1.0, ticks + 1) is None  # the same pid, another start: not ours
        assert Watched.open(process.pid, 1.0, 0) is not None  # 0: start time unknown, not checked
    finally:
        process.kill()
        process.wait()
    assert Watched.open(process.pid, 1.0, ticks) is None  # gone


def test_a_child_that_stops_on_sigterm_gets_nothing_more() -> None:
    process = start(POLITE)
    watched = Watched.open(process.pid, 10.0)
    assert watched is not None and watched.alive()
    log = io.StringIO()
    began = time.monotonic()
    assert finish_stop([watched], log) == 1
    assert process.wait(timeout=5) == 0  # its own handler ran: a clean exit, well inside the timeout
    assert time.monotonic() - began < 5.0
    assert "SIGABRT" not in log.getvalue()


def test_a_child_hung_with_the_gil_held_is_aborted_after_its_stop_timeout() -> None:
    """A child blocked on a futex with the GIL held ignores SIGTERM for good; the guardian aborts it after its
    stop timeout, so it cannot go on publishing on a domain id the next test reuses."""
    process = start(HUNG_WITH_GIL)
    wait_until_hung(process.pid)
    os.kill(process.pid, signal.SIGTERM)
    with pytest.raises(subprocess.TimeoutExpired):
        process.wait(timeout=1.0)  # the hang is real: SIGTERM alone does not end it
    watched = Watched.open(process.pid, 0.5)
    assert watched is not None
    log = io.StringIO()
    began = time.monotonic()
    finish_stop([watched], log)
    assert process.wait(timeout=5) == -signal.SIGABRT
    assert 0.5 <= time.monotonic() - began < 0.5 + ABORT_GRACE_S
    assert "SIGABRT" in log.getvalue() and "SIGKILL" not in log.getvalue()


def test_a_child_deaf_to_sigabrt_is_killed_with_its_group() -> None:
    process = start(DEAF)
    watched = Watched.open(process.pid, 0.2)
    assert watched is not None
    log = io.StringIO()
    finish_stop([watched], log)
    assert process.wait(timeout=5) == -signal.SIGKILL
    assert "SIGKILL" in log.getvalue()


def test_children_already_gone_need_no_stop() -> None:
    process = start(POLITE)
    watched = Watched.open(process.pid, 10.0)
    process.kill()
    process.wait()
    log = io.StringIO()
    assert watched is not None and finish_stop([watched], log) == 0
    assert log.getvalue() == ""


def test_a_killed_supervisor_leaves_no_child_hung_with_the_gil(tmp_path: Path) -> None:
    """A SIGKILLed supervisor leaves no child hung with the GIL held: the kernel's SIGTERM (PR_SET_PDEATHSIG)
    does nothing to such a child, and the guardian aborts it after its stop timeout."""
    parent, pid_file = supervise_in_a_process(tmp_path, HUNG_WITH_GIL, stop_timeout_s=1.0)
    child = None
    try:
        wait_for(lambda: "up" in _text(tmp_path / "sim.log"), 20.0, "the supervised sim logs up")
        child = int(pid_file.read_text())
        wait_until_hung(child)
        parent.kill()
        parent.wait()
        wait_for(lambda: not alive(child), 1.0 + ABORT_GRACE_S + 5, "the hung child ends after its supervisor")
        log = _text(tmp_path / "guardian.log")
        # it had its stop timeout (1 s) after the SIGTERM first, then the abort
        assert "SIGTERM" in log and f"pid {child} still runs 1 s after SIGTERM: SIGABRT" in log, log
    finally:
        parent.kill()
        if child is not None and alive(child):
            os.kill(child, signal.SIGKILL)


def test_a_normal_stop_ends_the_guardian_silently(tmp_path: Path) -> None:
    from pher_learner_node.stack.supervisor import ChildRole, ChildSpec, Supervisor

    sleeper = "import signal, sys, time; signal.signal(signal.SIGINT, lambda *a: sys.exit(0)); print('up', flush=True); time.sleep(60)"
    supervisor = Supervisor(
        [ChildSpec("sim", ChildRole.SIM, lambda r: [sys.executable, "-c", sleeper])], tmp_path, dict(os.environ)
    )
    supervisor.start()
    guardian = supervisor._guardian
    assert guardian is not None and guardian.process.poll() is None
    supervisor.stop()
    assert guardian.process.returncode == 0
    assert _text(tmp_path / "guardian.log") == ""


def _text(path: Path) -> str:
    return path.read_text(errors="replace") if path.is_file() else ""
