"""Supervisor with real (non-ROS) child processes: respawn with fresh argv, limits, clean stop, no orphans."""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from pher_learner_node.stack.supervisor import ChildRole, ChildSpec, EventKind, Supervisor, die_with_parent
from tests.harness.processes import alive
from tests.harness.waiting import wait_for

SLEEPER = "import signal, sys, time; signal.signal(signal.SIGINT, lambda *a: sys.exit(0)); print('up', flush=True); time.sleep(60)"
CRASHER = "import sys; print('crash', sys.argv[1], flush=True); sys.exit(3)"
# starts a grandchild that ignores SIGINT, then waits: only the process-group kill can reap it
PARENT_OF_STUBBORN = (
    "import subprocess, sys, time, signal; "
    "p = subprocess.Popen([sys.executable, '-c', 'import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); time.sleep(120)']); "
    "open(sys.argv[1], 'w').write(str(p.pid)); signal.signal(signal.SIGINT, lambda *a: sys.exit(0)); time.sleep(120)"
)


def python(code: str, *args: str):
    return lambda respawns: [sys.executable, "-c", code, *args, str(respawns)]


def test_crashing_sim_is_respawned_with_new_argv_until_the_limit(tmp_path: Path) -> None:
    supervisor = Supervisor(
        [ChildSpec("sim", ChildRole.SIM, lambda r: [sys.executable, "-c", CRASHER, f"respawn{r}"])],
        tmp_path / "logs", dict(os.environ), max_respawns=2, status_path=tmp_path / "supervisor.json",
    )  # fmt: skip
    supervisor.start()
    events = []
    wait_for(
        lambda: bool(events.extend(supervisor.poll())) or any(e.kind is EventKind.FAILED for e in events),
        10.0,
        "a FAILED event of the supervisor",
        describe=lambda: events,
    )
    assert [(e.kind, e.respawns, e.exit_code) for e in events] == [
        (EventKind.RESPAWNED, 1, 3), (EventKind.RESPAWNED, 2, 3), (EventKind.FAILED, 2, 3),
    ]  # fmt: skip
    log = (tmp_path / "logs" / "sim.log").read_text()
    assert "crash respawn0" in log and "crash respawn1" in log and "crash respawn2" in log
    status = json.loads((tmp_path / "supervisor.json").read_text())
    assert status["children"]["sim"]["respawns"] == 2 and status["children"]["sim"]["exit_codes"] == [3, 3, 3]
    supervisor.stop()


def test_a_crashed_recorder_is_respawned_within_max_respawns(tmp_path: Path) -> None:
    """A recorder crash does not end the run: it is respawned like a sim, and --max-respawns applies."""
    supervisor = Supervisor(
        [ChildSpec("recorder", ChildRole.RECORDER, python(CRASHER, "x"))], tmp_path, dict(os.environ), max_respawns=1
    )
    supervisor.start()
    events = []
    wait_for(
        lambda: bool(events.extend(supervisor.poll())) or any(e.kind is EventKind.FAILED for e in events),
        10.0,
        "a FAILED event of the supervisor",
        describe=lambda: events,
    )
    assert [(e.kind, e.respawns) for e in events] == [(EventKind.RESPAWNED, 1), (EventKind.FAILED, 1)]
    supervisor.stop()


def test_stop_sends_sigint_then_kills_every_process_group(tmp_path: Path) -> None:
    pid_file = tmp_path / "grandchild.pid"
    supervisor = Supervisor(
        [
            ChildSpec("sim", ChildRole.SIM, python(SLEEPER)),
            ChildSpec("learner", ChildRole.LEARNER, python(PARENT_OF_STUBBORN, str(pid_file)), stop_timeout_s=5.0),
        ],
        tmp_path / "logs", dict(os.environ), status_path=tmp_path / "supervisor.json",
    )  # fmt: skip
    supervisor.start()
    wait_for(lambda: pid_file.is_file() and pid_file.read_text().strip() != "", 10.0, "the child writes its pid file")
    wait_for(lambda: "up" in (tmp_path / "logs" / "sim.log").read_text(), 10.0, "the sim logs up")
    grandchild = int(pid_file.read_text())
    children = [supervisor.pid("sim"), supervisor.pid("learner")]
    assert alive(grandchild)
    codes = supervisor.stop()
    assert codes == {"sim": 0, "learner": 0}  # both handled SIGINT themselves
    wait_for(lambda: not alive(grandchild), 10.0, "the stubborn grandchild went with its group")
    assert not any(alive(pid) for pid in children if pid is not None)
    assert json.loads((tmp_path / "supervisor.json").read_text())["stop_exit_codes"] == {"sim": 0, "learner": 0}


def stop_a_stubborn_policy(code: str, tmp_path: Path, environment: dict[str, str]) -> dict[str, int | None]:
    """Start ``code`` as a policy with a 0.5 s stop timeout, once it printed "up" stop it (in < 5 s)."""
    supervisor = Supervisor([ChildSpec("policy", ChildRole.POLICY, python(code), stop_timeout_s=0.5)],
                            tmp_path, environment)  # fmt: skip
    supervisor.start()
    wait_for(lambda: "up" in (tmp_path / "policy.log").read_text(), 10.0, "the policy logs up")
    start = time.monotonic()
    codes = supervisor.stop()
    assert time.monotonic() - start < 5.0
    return codes


def test_a_child_that_ignores_sigint_is_aborted_with_its_stacks_in_the_log(tmp_path: Path) -> None:
    """A child still running after its stop timeout gets SIGABRT, and PYTHONFAULTHANDLER (set by the
    supervisor) writes where each of its threads was stuck into its log: the diagnosis of a CI run whose
    stop exit codes held a bare -9 and no clue which node hung, or where."""
    stubborn = (
        "import signal, time\n"
        "def stuck_in_shutdown():\n"
        "    time.sleep(60)\n"
        "signal.signal(signal.SIGINT, signal.SIG_IGN); print('up', flush=True); stuck_in_shutdown()"
    )
    environment = {k: v for k, v in os.environ.items() if k != "PYTHONFAULTHANDLER"}
    assert stop_a_stubborn_policy(stubborn, tmp_path, environment) == {"policy": -signal.SIGABRT}
    log = (tmp_path / "policy.log").read_text()
    assert "Fatal Python error: Aborted" in log and "in stuck_in_shutdown" in log, log


def test_a_child_that_ignores_sigint_and_sigabrt_is_killed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("pher_learner_node.stack.supervisor.ABORT_GRACE_S", 0.5)
    stubborn = (
        "import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); "
        "signal.signal(signal.SIGABRT, signal.SIG_IGN); print('up', flush=True); time.sleep(60)"
    )
    assert stop_a_stubborn_policy(stubborn, tmp_path, dict(os.environ)) == {"policy": -signal.SIGKILL}


def test_names_must_be_unique(tmp_path: Path) -> None:
    spec = ChildSpec("sim", ChildRole.SIM, python(SLEEPER))
    with pytest.raises(ValueError, match="unique"):
        Supervisor([spec, spec], tmp_path, {})


def supervise_in_a_process(tmp_path: Path, child_code: str, stop_timeout_s: float = 10.0) -> tuple[Any, Path]:
    """A Python process that supervises one child 'sim' (``python -c child_code``, logs in ``tmp_path``) and
    then sleeps, so a test can SIGKILL the supervisor; returns the process and the file it writes the child's pid to."""
    import subprocess

    pid_file = tmp_path / "child.pid"
    script = tmp_path / "supervise.py"
    script.write_text(
        "import os, sys, time\n"
        "from pathlib import Path\n"
        "from pher_learner_node.stack.supervisor import ChildRole, ChildSpec, Supervisor\n"
        f"spec = ChildSpec('sim', ChildRole.SIM, lambda r: [sys.executable, '-c', {child_code!r}], stop_timeout_s={stop_timeout_s!r})\n"
        f"s = Supervisor([spec], Path({str(tmp_path)!r}), dict(os.environ))\n"
        "s.start()\n"
        f"Path({str(pid_file)!r}).write_text(str(s.pid('sim')))\n"
        "time.sleep(60)\n"
    )
    return subprocess.Popen([sys.executable, str(script)], env=dict(os.environ)), pid_file


def test_a_child_whose_parent_died_before_its_prctl_never_runs() -> None:
    """``PR_SET_PDEATHSIG`` covers only a parent that dies after the child's prctl, so a parent SIGKILLed
    between the fork and the prctl would leave a child that execs its node and lives on as an orphan. The
    child checks after the prctl that its parent is still the one that started it, and exits with 143
    before the exec.

    Here the dead parent is stood in for by a pid that is not the child's parent (this test's own parent)."""
    import subprocess

    marker = "the child ran"
    child = subprocess.Popen([sys.executable, "-c", f"print({marker!r})"], stdout=subprocess.PIPE,
                             preexec_fn=die_with_parent(os.getppid()))  # fmt: skip
    out, _ = child.communicate(timeout=30)
    assert child.returncode == 128 + signal.SIGTERM and marker not in out.decode()
    child = subprocess.Popen([sys.executable, "-c", f"print({marker!r})"], stdout=subprocess.PIPE,
                             preexec_fn=die_with_parent(os.getpid()))  # fmt: skip
    out, _ = child.communicate(timeout=30)
    assert child.returncode == 0 and marker in out.decode()


def test_children_die_with_a_killed_supervisor(tmp_path: Path) -> None:
    """Even SIGKILL of run_stack (no chance to stop anyone) leaves no orphan: PR_SET_PDEATHSIG."""
    parent, pid_file = supervise_in_a_process(tmp_path, SLEEPER)
    try:
        wait_for(lambda: pid_file.is_file() and pid_file.read_text() != "", 10.0, "the child writes its pid file")
        child = int(pid_file.read_text())
        wait_for(lambda: "up" in (tmp_path / "sim.log").read_text(), 10.0, "the sim logs up")
        parent.kill()
        parent.wait()
        wait_for(lambda: not alive(child), 10.0, "the child exits with its supervisor")
    finally:
        parent.kill()
