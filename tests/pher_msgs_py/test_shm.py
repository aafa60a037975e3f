"""Fast DDS leftovers in /dev/shm: zombie segments and ports of dead processes are removed, live ones kept.

- Without privileges: the rule on a directory of real files, locked (``flock``) by a real live process or not.
- As root with ``unshare``: real DDS processes in a private /dev/shm (a tmpfs of their own mount namespace),
  so the counts are exact whatever else runs on the machine: ``pher-topic shm-clean`` after a SIGKILL, and a
  whole ``run_stack`` run with a SIGKILLed sim, after which the number of Fast DDS files equals the number
  before it (0).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from pher_msgs_py.shm import clean_zombies, fastdds_files

ROOT = Path(__file__).resolve().parents[2]
HOLD_LOCK = "import fcntl, sys, time; f = open(sys.argv[1], 'ab'); fcntl.flock(f, fcntl.LOCK_EX); print('locked', flush=True); time.sleep(60)"


def _fake_segment(directory: Path, name: str) -> None:
    (directory / name).write_bytes(b"\0" * 64)
    (directory / f"{name}_el").write_bytes(b"")


def test_unlocked_segments_and_ports_are_removed_locked_ones_kept(tmp_path: Path) -> None:
    live, dead = "fastrtps_0123456789abcdef", "fastrtps_fedcba9876543210"
    _fake_segment(tmp_path, live)
    _fake_segment(tmp_path, dead)
    _fake_segment(tmp_path, "fastrtps_port7411")
    (tmp_path / "sem.fastrtps_port7411_mutex").write_bytes(b"")
    (tmp_path / "unrelated_file").write_bytes(b"")
    holder = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, str(tmp_path / f"{live}_el")], stdout=subprocess.PIPE)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == b"locked"
        young = clean_zombies(tmp_path, min_age_s=60.0)
        assert young.removed == [], "lock files younger than min_age_s are left alone"
        dry = clean_zombies(tmp_path, min_age_s=0.0, dry_run=True)
        assert sorted(dry.removed) == sorted([dead, f"{dead}_el", "fastrtps_port7411", "fastrtps_port7411_el",
                                              "sem.fastrtps_port7411_mutex"])  # fmt: skip
        assert len(fastdds_files(tmp_path)) == 7
        report = clean_zombies(tmp_path, min_age_s=0.0, keep={f"{dead}_el"})
        assert (report.zombie_segments, report.zombie_ports, report.segments_in_use) == (0, 1, 2)
        report = clean_zombies(tmp_path, min_age_s=0.0)
        assert sorted(fastdds_files(tmp_path)) == [live, f"{live}_el"]
        assert (tmp_path / "unrelated_file").exists()
    finally:
        holder.kill()
        holder.wait()
    clean_zombies(tmp_path, min_age_s=0.0)  # its owner is dead now
    assert fastdds_files(tmp_path) == set()


def _private_shm() -> bool:
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        return False
    probe = ["unshare", "-m", "--propagation", "private", "sh", "-c", "mount -t tmpfs tmpfs /dev/shm"]
    return subprocess.run(probe, capture_output=True).returncode == 0


needs_private_shm = pytest.mark.skipif(not _private_shm(), reason="needs root and unshare for a private /dev/shm")


def _in_private_shm(script: str, timeout: float) -> subprocess.CompletedProcess[str]:
    """Run a shell script in a mount namespace of its own with a fresh tmpfs on /dev/shm; kill its group on timeout."""
    body = "mount -t tmpfs tmpfs /dev/shm || exit 97\n" + textwrap.dedent(script)
    argv = ["unshare", "-m", "--propagation", "private", "sh", "-c", body]
    process = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                               start_new_session=True)  # fmt: skip
    try:
        stdout, stderr = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)  # run_stack's children follow it (PR_SET_PDEATHSIG)
        stdout, stderr = process.communicate()
        pytest.fail(f"timed out after {timeout} s:\n{stdout[-3000:]}\n{stderr[-3000:]}")
    return subprocess.CompletedProcess(argv, process.returncode, stdout, stderr)


PARTICIPANT = "import rclpy, time; rclpy.init(); n = rclpy.create_node('shm_probe'); time.sleep(60)"


@pytest.mark.dds
@needs_private_shm
def test_shm_clean_removes_a_killed_participants_files_and_keeps_a_live_ones() -> None:
    result = _in_private_shm(
        f"""
        count() {{ ls -A /dev/shm | grep -c fastrtps; }}
        echo before $(count)
        {sys.executable} -c "{PARTICIPANT}" & live=$!
        until [ $(count) -gt 0 ]; do sleep 0.2; done; sleep 2; echo live $(count)
        live_count=$(count)
        {sys.executable} -c "{PARTICIPANT}" & doomed=$!
        until [ $(count) -gt $live_count ]; do sleep 0.2; done; sleep 2
        kill -9 $doomed; wait $doomed; echo killed $(count)
        {sys.executable} -m pher_msgs_py.tools.topic shm-clean --min-age 0
        echo cleaned $(count)
        kill -9 $live; wait $live; true
        """,
        timeout=120,
    )
    counts = {line.split()[0]: int(line.split()[1]) for line in result.stdout.splitlines() if line.split()[0]
              in ("before", "live", "killed", "cleaned")}  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    assert counts["before"] == 0 and counts["live"] > 0
    assert counts["killed"] > counts["live"], "a SIGKILLed participant leaves its files"
    assert counts["cleaned"] == counts["live"], result.stdout
    assert "zombie segment(s)" in result.stdout


@pytest.mark.dds
@needs_private_shm
def test_run_stack_leaves_no_files_of_its_sigkilled_children(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    result = _in_private_shm(
        f"""
        echo before $(ls -A /dev/shm | grep -c fastrtps)
        {sys.executable} scripts/run_stack.py --env FetchReach-v4 --epochs 1 --num-sims 1 --out {run_dir} \\
            --train.cycles_per_epoch 2 --train.test_episodes 1 --no-progress --no-plot & stack=$!
        # the learner has heard the sim's spec over DDS: the sim's participant and its shared memory are up
        until [ -f {run_dir}/logs/learner.log ] && grep -q "listening to fetch_reach_0 (training)" {run_dir}/logs/learner.log; do sleep 0.2; done
        sim=$({sys.executable} -c "import json; print(json.load(open('{run_dir}/supervisor.json'))['children']['fetch_reach_0']['pid'])")
        kill -9 $sim
        wait $stack; echo rc $?
        echo after $(ls -A /dev/shm | grep -c fastrtps)
        ls -A /dev/shm
        """,
        timeout=480,
    )
    lines = dict(
        line.split(maxsplit=1) for line in result.stdout.splitlines() if line.startswith(("before", "after", "rc"))
    )
    assert lines.get("rc") == "0", result.stdout[-3000:] + result.stderr[-3000:]
    summary = (run_dir / "summary.json").read_text()
    assert '"fetch_reach_0": 1' in summary, summary  # the sim was SIGKILLed and respawned
    assert lines["before"] == "0" and lines["after"] == "0", result.stdout[-2000:] + summary
