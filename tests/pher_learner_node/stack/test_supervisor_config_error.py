"""A child that exits with the config-error code 2 is never respawned, and its error line is reported; and
run_stack refuses bad input up front (one line, exit 2, no child started).

``run_stack.py --env FetchPush-v9`` and ``run_stack.py --out /proc/x`` are each one error line and exit 2
before any child starts: no sims started and respawned for an unknown env, no traceback."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pher_learner_node.stack.supervisor import ChildRole, ChildSpec, EventKind, Supervisor
from pher_msgs_py.exit_codes import ExitCode
from tests.harness.processes import alive
from tests.harness.waiting import poll, wait_for

REPOSITORY = Path(__file__).resolve().parents[3]
BAD_PARAMETER = (
    "import sys; print('[INFO] starting', flush=True); "
    "print('pher_sim_node: error: env_id is not supported', file=sys.stderr, flush=True); "
    "print('shutting down', flush=True); sys.exit(2)"
)


@pytest.mark.parametrize("role", [ChildRole.SIM, ChildRole.POLICY, ChildRole.LEARNER])
def test_a_config_error_exit_is_never_respawned_and_its_error_line_is_reported(role: ChildRole, tmp_path: Path) -> None:
    supervisor = Supervisor([ChildSpec("child", role, lambda r: [sys.executable, "-c", BAD_PARAMETER])],
                            tmp_path / "logs", dict(os.environ), max_respawns=3)  # fmt: skip
    supervisor.start()
    events = []
    wait_for(lambda: events.extend(supervisor.poll()) or events, 20.0, "a supervisor event")
    assert [(e.kind, e.exit_code, e.respawns) for e in events] == [(EventKind.FAILED, ExitCode.CONFIG_ERROR, 0)]
    assert events[0].error_line == "pher_sim_node: error: env_id is not supported"
    assert supervisor.children["child"].pids and len(supervisor.children["child"].pids) == 1
    supervisor.stop()


def run_stack(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(REPOSITORY / "scripts" / "run_stack.py"), *args, "--no-progress"],
                          capture_output=True, text=True, timeout=60, cwd=cwd)  # fmt: skip


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--env", "FetchPush-v9"], "run_stack: --env: env_id 'FetchPush-v9' is not a supported goal environment; "
                                    "supported ids: FetchPickAndPlace-v4, "),
        (["--env", "FetchReach-v4", "--out", "/proc/x"], "run_stack: --out /proc/x: cannot create or write there"),
        (["--env", "FetchReach-v4", "--record", "/proc/bag"], "run_stack: --record /proc/bag: cannot create or write"),
    ],
)  # fmt: skip
def test_run_stack_refuses_bad_input_before_starting_anything(args: list[str], message: str, tmp_path: Path) -> None:
    result = run_stack(*args, cwd=tmp_path)
    assert result.returncode == 2, result.stderr[-2000:]
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(message), result.stderr[-2000:]
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "runs").exists()  # no run folder, so no child was started


def child_logs(run_dir: Path) -> str:
    """The tail of every child's log, after SIGABRT to the children still alive (they run with
    PYTHONFAULTHANDLER=1, so each dumps its threads' stacks into its log first)."""
    status = run_dir / "supervisor.json"
    children = json.loads(status.read_text())["children"] if status.is_file() else {}
    aborted = []
    for child in children.values():
        pid = child.get("pid")
        cmdline = Path(f"/proc/{pid}/cmdline")
        with contextlib.suppress(OSError):  # gone already; and never a reused pid that is not a node of ours
            if pid and b"pher_" in cmdline.read_bytes():
                os.kill(int(pid), signal.SIGABRT)
                aborted.append(int(pid))
    # each dumps its stacks, then dies of the abort (a report, not an assertion: no raise if one lingers)
    poll(lambda: not any(alive(pid) for pid in aborted), 10.0, lambda: time.sleep(0.05))
    logs = sorted((run_dir / "logs").glob("*.log")) if (run_dir / "logs").is_dir() else []
    return "\n".join(f"--- {log.name}\n{log.read_text(errors='replace')[-3000:]}" for log in logs)


@pytest.mark.dds
@pytest.mark.timeout(90)
def test_run_stack_stops_at_a_childs_config_error_and_shows_its_line(tmp_path: Path) -> None:
    """A sim that exits 2 (here: a bad ``sim.timeout_policy`` in the config dir) stops the run at once, without
    respawns, and run_stack's last line names the child and its error. If the stop ever hangs (seen once on a CI
    runner: run_stack printed "stopping the nodes" and was still waiting 50 s later; not reproduced in 23
    SIGINTs at 0.3-6 s into a learner's start), the failure shows every child's log and stacks."""
    import shutil

    config_dir = tmp_path / "config"
    shutil.copytree(REPOSITORY / "config", config_dir)
    stack_yaml = config_dir / "stack.yaml"
    stack_yaml.write_text(stack_yaml.read_text() + "    sim:\n      timeout_policy: sometimes\n")
    run_dir = tmp_path / "run"
    try:
        result = run_stack("--env", "FetchReach-v4", "--num-sims", "1", "--out", str(run_dir), "--config-dir",
                           str(config_dir), "--no-plot", cwd=tmp_path)  # fmt: skip
    except subprocess.TimeoutExpired as error:
        pytest.fail(f"run_stack did not stop within 60 s: {error.stdout!r} {error.stderr!r}\n{child_logs(run_dir)}")
    assert result.returncode == 1, result.stderr[-3000:]
    assert "respawned" not in result.stderr
    last = result.stderr.strip().splitlines()[-1]
    assert last.startswith("run_stack: failed (fetch_reach_") and "timeout_policy must be one of" in last, last
    children = json.loads((run_dir / "supervisor.json").read_text())["children"]
    failed = [name for name, child in children.items() if child["exit_codes"][:1] == [ExitCode.CONFIG_ERROR]]
    assert failed and all(children[name]["respawns"] == 0 for name in children)
