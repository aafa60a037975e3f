"""Grids on a real two-node Ray cluster on the local host (``ray start --head`` + ``ray start --address``).

- compare.py --executor ray runs each (mode, seed) as a Ray task, on both nodes, and its CSVs equal the
  local runner's in every column but wall-clock;
- a grid cancelled (SIGTERM) mid-run stops its Ray task's train_local, leaves no process, and the rerun
  resumes from the checkpoint to the same CSV;
- config_search.py --executor ray stops a run at its target by cancelling its task.

The cluster listens on 127.0.0.1 only, with a private --temp-dir and usage stats off; its processes are
stopped by their process groups at teardown.
"""

from __future__ import annotations

import contextlib
import csv
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

pytest.importorskip("ray", reason="Ray is in the optional extra: pip install '.[cluster]'")

from pher_learner_node.experiments.grid import Job
from pher_learner_node.experiments.ray_runner import STOP_FILE, _run_in_process_group, task_cpus
from tests.harness.waiting import poll, wait_for

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[3]
COMPARE = ROOT / "scripts" / "compare.py"
SEARCH = ROOT / "scripts" / "config_search.py"
RAY = str(Path(sys.executable).with_name("ray"))
TINY = ["--cycles", "10", "--episodes-per-cycle", "1", "--num-envs", "1", "--updates-per-cycle", "2",
        "--batch-size", "32", "--network.hidden_size", "16", "--test-episodes", "2", "--torch-threads", "1"]  # fmt: skip
SLOW_EPOCHS = [*TINY, "--cycles", "60"]
"""Epochs of ~3 s on an idle machine (TINY's take 0.7 s): a cancel sent after the first one lands long
before the second ends (with TINY's epochs a 2-epoch run can finish before the cancel lands)."""
WALL_CLOCK = ("wall_s",)


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def environment() -> dict[str, str]:
    python_path = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH", "")]))
    # a loaded CI machine may need more than Ray's default 10 s for a raylet to register
    return {
        **os.environ,
        "RAY_USAGE_STATS_ENABLED": "0",
        "PYTHONPATH": python_path,
        "RAY_raylet_start_wait_time_s": "120",
        "RAY_agent_register_timeout_ms": "120000",
    }


def start_node(argv: list[str], log: Path) -> subprocess.Popen[bytes]:
    handle = open(log, "wb")  # noqa: SIM115 - the node's log while it lives
    process = subprocess.Popen([RAY, "start", *argv, "--block"], stdout=handle, stderr=subprocess.STDOUT,
                               env=environment(), start_new_session=True)  # fmt: skip
    started = lambda: "Ray runtime started" in log.read_text(errors="replace")  # noqa: E731
    if poll(lambda: started() or process.poll() is not None, 150.0, lambda: time.sleep(0.2)) and started():
        return process
    stop_group(process)
    raise AssertionError(f"ray start {argv} did not come up:\n{log.read_text(errors='replace')[-3000:]}")


def stop_group(process: subprocess.Popen[bytes]) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(process.pid, signal.SIGTERM)
    with contextlib.suppress(subprocess.TimeoutExpired):
        process.wait(timeout=5)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(process.pid, signal.SIGKILL)  # raylets, GCS, workers: all in the node's group
    process.wait(timeout=15)


@pytest.fixture(scope="module")
def ray_cluster() -> Iterator[str]:
    """A head and a second node, one CPU each, on 127.0.0.1; yields the head's address."""
    temp_dir = Path(tempfile.mkdtemp(prefix="pher_ray_", dir="/tmp"))  # short: Ray's socket paths are bounded
    port = free_port()
    address = f"127.0.0.1:{port}"
    nodes: list[subprocess.Popen[bytes]] = []
    try:
        nodes.append(start_node(["--head", "--node-ip-address=127.0.0.1", f"--port={port}", "--num-cpus=1",
                                 "--include-dashboard=false", f"--dashboard-port={free_port()}",
                                 "--disable-usage-stats", f"--temp-dir={temp_dir}"], temp_dir / "head.log"))  # fmt: skip
        nodes.append(start_node([f"--address={address}", "--node-ip-address=127.0.0.1", "--num-cpus=1",
                                 "--disable-usage-stats"], temp_dir / "node.log"))  # fmt: skip
        yield address
    finally:
        for node in reversed(nodes):
            stop_group(node)
        shutil.rmtree(temp_dir, ignore_errors=True)


def compare(grid: Path, results: Path, seeds: list[int], epochs: int, ray: str | None,
            train: list[str] = TINY, jobs: int = 1) -> list[str]:  # fmt: skip
    executor = ["--executor", "ray", "--ray-address", ray] if ray else ["--jobs", str(jobs)]
    return [sys.executable, str(COMPARE), "--env", "FetchReach-v4", "--modes", "pher", "--seeds", *map(str, seeds),
            "--epochs", str(epochs), "--grid-dir", str(grid), "--results-dir", str(results), *executor, "--", *train]  # fmt: skip


def run(command: list[str], timeout: float) -> subprocess.CompletedProcess[str]:
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=timeout, env=environment())
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return result


def rows(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def deterministic(path: Path) -> list[dict[str, str]]:
    """Every column but wall-clock (the CSV must have one, and more than it)."""
    table = rows(path)
    assert table and set(WALL_CLOCK) < set(table[0]), path
    return [{k: v for k, v in row.items() if k not in WALL_CLOCK} for row in table]


def trainers_of(folder: Path) -> list[int]:
    """Live train_local processes writing into ``folder``."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            with contextlib.suppress(OSError):
                command = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
                state = (entry / "stat").read_text().rsplit(")", 1)[-1].split()[0]
                if "pher_learner_node.training.train_local" in command and str(folder) in command and state != "Z":
                    found.append(int(entry.name))
    return found


def test_the_task_gets_the_runs_torch_threads_as_cpus() -> None:
    command = (
        sys.executable,
        "-m",
        "pher_learner_node.training.train_local",
        "--env",
        "FetchReach-v4",
        "--torch-threads",
        "3",
    )
    assert task_cpus(Job("x", Path("x"), command)) == 3


def test_a_ray_grid_equals_the_local_grid_and_a_cancelled_one_resumes(ray_cluster: str, tmp_path: Path) -> None:
    local = tmp_path / "local"
    # the reference: both seeds side by side (one core each), as on the two one-CPU Ray nodes
    run(compare(local, tmp_path / "local_results", [0, 1], 2, None, SLOW_EPOCHS, jobs=2), timeout=300)

    # On Ray: cancelled (SIGTERM) once seed 0 has finished its first epoch, then resumed to the end.
    on_ray = tmp_path / "ray"
    progress = on_ray / "pher" / "seed0" / "progress.csv"
    process = subprocess.Popen(compare(on_ray, tmp_path / "ray_results", [0, 1], 2, ray_cluster, SLOW_EPOCHS), cwd=ROOT,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=environment())  # fmt: skip
    wait_for(lambda: rows(progress) or process.poll() is not None, 180.0, "seed 0's first epoch on Ray")
    assert len(rows(progress)) == 1, "the first epoch never finished (or the whole run did before the cancel)"
    process.send_signal(signal.SIGTERM)
    output, _ = process.communicate(timeout=90)
    assert process.returncode == 130 and "rerun the same command" in output, output
    assert "[ray] stopped (task cancelled)" in (on_ray / "pher" / "seed0" / "train.log").read_text()
    wait_for(lambda: not trainers_of(on_ray), 30.0, "the cancelled Ray task's train_local ends", interval=0.2)
    assert len(rows(progress)) == 1
    assert not (on_ray / "pher" / "seed0" / STOP_FILE).exists(), "the task left its stop request behind"

    resumed = run(compare(on_ray, tmp_path / "ray_results", [0, 1], 2, ray_cluster, SLOW_EPOCHS), timeout=300).stdout
    assert "[resume] pher seed 0: from epoch 1 to 2" in resumed, resumed
    assert "ray)" in resumed
    nodes = set()
    for seed in (0, 1):
        folder = on_ray / "pher" / f"seed{seed}"
        assert deterministic(folder / "progress.csv") == deterministic(local / "pher" / f"seed{seed}" / "progress.csv")
        assert len(rows(folder / "progress.csv")) == 2
        nodes |= set(re.findall(r"\[ray\] node (\w+)", (folder / "train.log").read_text()))
    assert len(nodes) == 2, f"every run on one node: {nodes}"  # one CPU per node: the two ran side by side


QUICK_DEMO = ["--cycles", "10", "--episodes-per-cycle", "4", "--num-envs", "2", "--updates-per-cycle", "20",
              "--batch-size", "256", "--network.hidden_size", "64", "--test-episodes", "10", "--torch-threads", "1"]  # fmt: skip
"""config/env/FetchReach-v4.yaml: test success 1.0 within 3-5 epochs of 2000 env steps."""


def test_a_search_on_ray_stops_a_run_at_its_target(ray_cluster: str, tmp_path: Path) -> None:
    search_dir = tmp_path / "search"
    command = [sys.executable, str(SEARCH), "--env", "FetchReach-v4", "--seeds", "0", "--target", "0.5",
               "--max-env-steps", "40000", "--candidate", "demo=", "--search-dir", str(search_dir),
               "--results-dir", str(tmp_path / "results"), "--executor", "ray", "--ray-address", ray_cluster,
               "--", *QUICK_DEMO]  # fmt: skip
    output = run(command, timeout=240).stdout
    assert "[stop]   demo seed 0: stop rule met" in output, output
    successes = [float(row["test_success"]) for row in rows(search_dir / "demo" / "seed0" / "progress.csv")]
    crossing = next(i for i, value in enumerate(successes) if value >= 0.5)
    # checked once a second, a FetchReach epoch takes seconds: stopped within an epoch of the crossing (of 20)
    assert len(successes) <= crossing + 2, successes
    assert "[ray] stopped (task cancelled)" in (search_dir / "demo" / "seed0" / "train.log").read_text()
    assert not trainers_of(search_dir)


def test_the_stop_file_alone_stops_a_task_s_run(ray_cluster: str, tmp_path: Path) -> None:
    """The driver's second channel, the stop file, stops a task's run without any Ray interrupt (a run can
    miss ``ray.cancel`` and would otherwise go on to its end)."""
    import ray

    folder = tmp_path / "run"
    argv = ["-m", "pher_learner_node.training.train_local", "--env", "FetchReach-v4", "--replay", "pher", "--seed", "0",
            "--epochs", "50", "--out", str(folder), "--no-progress", "--no-plot", *TINY]  # fmt: skip
    ray.init(address=ray_cluster, log_to_driver=False, runtime_env={"env_vars": {"RAY_USAGE_STATS_ENABLED": "0"}})
    try:
        overrides = {"PYTHONPATH": environment()["PYTHONPATH"]}
        task = ray.remote(max_retries=0)(_run_in_process_group)
        reference = task.remote(argv, str(folder), str(ROOT), overrides, 30.0, STOP_FILE)
        wait_for(
            lambda: rows(folder / "progress.csv"), 180.0, "the task's first epoch",
            describe=lambda: (folder / "train.log").read_text(errors="replace")[-3000:],
        )  # fmt: skip
        (folder / STOP_FILE).touch()
        code = ray.get(reference, timeout=60)
    finally:
        ray.shutdown()
    assert code == -signal.SIGTERM
    assert "[ray] stopped (task cancelled)" in (folder / "train.log").read_text()
    assert 1 <= len(rows(folder / "progress.csv")) < 50
    assert not (folder / STOP_FILE).exists() and not trainers_of(folder)


def test_ray_address_without_the_ray_executor_is_refused(tmp_path: Path) -> None:
    result = subprocess.run([*compare(tmp_path / "g", tmp_path / "r", [0], 1, None)[:-len(TINY) - 1],
                             "--ray-address", "127.0.0.1:1"], cwd=ROOT, capture_output=True, text=True, timeout=60)  # fmt: skip
    assert result.returncode == 2 and "--ray-address goes with --executor ray" in result.stderr
