"""Run a grid's train_local jobs on a Ray cluster: the same contract as :func:`grid.run_jobs`.

    python scripts/compare.py ... --executor ray --ray-address HEAD_IP:6379 -- --torch-threads 1

Each job (one (mode, seed) or (candidate, seed) run) is one Ray task with ``num_cpus`` = the run's
``train.torch_threads``, so the cluster's CPUs decide how many run at once (``--jobs`` is not used).
The task starts today's ``python -m pher_learner_node.training.train_local ...`` argv with the worker's own
Python, in its own process group, with its output appended to ``<run folder>/train.log`` (headed by
the Ray node that ran it). When a task is cancelled (Ctrl-C or SIGTERM of the script, or a search's
stop rule) the task SIGTERMs the group (train_local writes its checkpoint after every epoch), SIGKILLs
it after a grace period, and the child also dies with the worker (``PR_SET_PDEATHSIG``). A cancel is
sent twice: ``ray.cancel`` (a KeyboardInterrupt in the task) and a ``STOP_FILE`` written into the run
folder, which the task polls every 0.2 s. So a run stops even when Ray's interrupt is late or lost
(a run that misses it would otherwise go on to its end). The runner removes a stale ``STOP_FILE`` before it
submits the job.

Resume semantics are the local runner's: the caller skips finished runs and passes ``--resume`` to
unfinished ones, so the run folders (and the checkout, which is the task's working directory and
``PYTHONPATH``) must be on storage every node sees at the same path. train_local starts no ROS node;
the tasks still get ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``. Ray's usage stats are always off.
Without ``--ray-address`` a private local Ray is started (``address="local"``, no dashboard).
"""

from __future__ import annotations

import argparse
import functools
import os
import signal
import time
from collections.abc import Sequence
from enum import Enum
from pathlib import Path
from typing import Any

from pher_learner_node.experiments.grid import (
    REPOSITORY,
    GridError,
    Job,
    JobRunner,
    Reporter,
    StopRule,
    report_outcome,
    train_local_config,
)

USAGE_STATS_VARIABLE = "RAY_USAGE_STATS_ENABLED"
GRACE_S = 30.0
POLL_S = 0.5
STOP_FILE = "ray_stop_request"
"""In a run folder: the driver asks the task to stop its run (written on cancel, removed on submit)."""
TRAIN_MODULE = "pher_learner_node.training.train_local"


class Executor(Enum):
    """Where a grid's runs execute (``--executor``)."""

    LOCAL = "local"
    """Subprocesses on the local host, ``--jobs`` at a time (grid.run_jobs)."""
    RAY = "ray"
    """Ray tasks on the cluster at ``--ray-address`` (default: a private local Ray)."""


def add_executor_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--executor", choices=[e.value for e in Executor], default=Executor.LOCAL.value,
                        help="local: subprocesses here (default); ray: one Ray task per run, num_cpus = "
                             "--torch-threads (run folders on storage every node sees)")  # fmt: skip
    parser.add_argument("--ray-address", default=None, metavar="HOST:PORT",
                        help="--executor ray: the cluster's head (default: start a private local Ray)")  # fmt: skip


def executor_runner(args: argparse.Namespace) -> JobRunner | None:
    """None for the local runner, else the Ray runner bound to ``--ray-address``; GridError for bad options."""
    if Executor(args.executor) is Executor.LOCAL:
        if args.ray_address is not None:
            raise GridError("--ray-address goes with --executor ray")
        return None
    return functools.partial(_runner, address=args.ray_address)


def _runner(jobs: Sequence[Job], report: Reporter, stop: StopRule | None, address: str | None) -> list[Job]:
    return run_jobs_on_ray(jobs, report, stop, address)


def task_cpus(job: Job) -> int:
    """``train.torch_threads`` of the job's train_local argv (``python -m pher_learner_node.training.train_local ...``)."""
    command = list(job.command)
    if TRAIN_MODULE not in command:
        raise GridError(f"{job.label}: not a train_local command: {command}")
    return train_local_config(command[command.index(TRAIN_MODULE) + 1 :]).train.torch_threads


def connect(address: str | None, temp_dir: Path | None = None) -> Any:
    """``ray`` connected to ``address`` (or a new private local Ray), usage stats off."""
    os.environ[USAGE_STATS_VARIABLE] = "0"
    try:
        import ray
    except ImportError:
        raise GridError("--executor ray needs Ray: pip install '.[cluster]'") from None
    runtime_env = {"env_vars": {USAGE_STATS_VARIABLE: "0"}}
    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    if address:
        ray.init(address=address, log_to_driver=False, runtime_env=runtime_env)
    else:
        ray.init(address="local", include_dashboard=False, log_to_driver=False, runtime_env=runtime_env,
                 _temp_dir=str(temp_dir) if temp_dir is not None else None)  # fmt: skip
    for sig, handler in handlers.items():  # ray.init installs its own; SIGTERM must still stop the grid cleanly
        signal.signal(sig, handler)
    return ray


def _run_in_process_group(
    arguments: list[str], folder: str, cwd: str, overrides: dict[str, str], grace_s: float, stop_file: str
) -> int:
    """The Ray task (pickled by value: it needs only the standard library on the worker)."""
    import contextlib
    import ctypes
    import os
    import signal
    import subprocess
    import sys

    import ray

    worker_pid = os.getpid()

    def die_with_worker() -> None:
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL("libc.so.6").prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
        if os.getppid() != worker_pid:  # the worker died before the prctl: no signal will come
            os._exit(128 + signal.SIGTERM)

    def stop(child: subprocess.Popen[bytes], log: Any) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(child.pid, signal.SIGTERM)
        try:
            child.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(child.pid, signal.SIGKILL)
            child.wait()
        log.write(f"[ray] stopped (task cancelled): exit {child.returncode}\n")
        with contextlib.suppress(OSError):
            os.remove(os.path.join(folder, stop_file))

    argv = [sys.executable, *arguments]
    env = {**os.environ, **overrides}
    os.makedirs(folder, exist_ok=True)
    with open(os.path.join(folder, "train.log"), "a") as log:
        log.write(f"\n[ray] node {ray.get_runtime_context().get_node_id()}\n$ {' '.join(argv)}\n")
        log.flush()
        child = subprocess.Popen(argv, cwd=cwd, env=env, stdout=log, stderr=subprocess.STDOUT,
                                 start_new_session=True, preexec_fn=die_with_worker)  # fmt: skip
        stop_request = os.path.join(folder, stop_file)
        try:
            while child.poll() is None:
                if os.path.exists(stop_request):  # the driver's cancel, should Ray's interrupt not come
                    stop(child, log)
                    return int(child.returncode)
                time.sleep(0.2)
        except BaseException:  # KeyboardInterrupt / TaskCancelledError from ray.cancel
            stop(child, log)
            raise
        return int(child.returncode)


def run_jobs_on_ray(
    jobs: Sequence[Job],
    report: Reporter = print,
    stop: StopRule | None = None,
    address: str | None = None,
    temp_dir: Path | None = None,
) -> list[Job]:
    """Run every job as a Ray task (see the module docstring); returns the jobs that failed.

    KeyboardInterrupt cancels every running task (each stops its run) and propagates.
    """
    if not jobs:
        return []
    ray = connect(address, temp_dir)
    try:
        return _drive(ray, jobs, report, stop)
    finally:
        ray.shutdown()


def _drive(ray: Any, jobs: Sequence[Job], report: Reporter, stop: StopRule | None) -> list[Job]:
    task = ray.remote(max_retries=0)(_run_in_process_group)
    python_path = os.pathsep.join(filter(None, [str(REPOSITORY), os.environ.get("PYTHONPATH", "")]))
    overrides = {"PYTHONPATH": python_path, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", USAGE_STATS_VARIABLE: "0"}
    running: dict[Any, tuple[Job, float]] = {}
    for job in jobs:
        arguments = list(job.command[1:])  # the worker's own Python runs it
        (job.folder / STOP_FILE).unlink(missing_ok=True)
        reference = task.options(num_cpus=task_cpus(job)).remote(
            arguments, str(job.folder), str(REPOSITORY), overrides, GRACE_S, STOP_FILE
        )
        running[reference] = (job, time.monotonic())
    stopped: set[Any] = set()
    failed: list[Job] = []
    last_check = time.monotonic()
    try:
        while running:
            ready, _ = ray.wait(list(running), num_returns=1, timeout=POLL_S)
            if stop is not None and time.monotonic() - last_check >= 1.0:
                last_check = time.monotonic()
                for reference, (job, _started) in running.items():
                    if reference not in stopped and stop(job.folder):
                        stopped.add(reference)
                        cancel(ray, reference, job)
            for reference in ready:
                job, started = running.pop(reference)
                elapsed = time.monotonic() - started
                try:
                    code = ray.get(reference)
                except (ray.exceptions.TaskCancelledError, ray.exceptions.RayTaskError) as error:
                    code = None if reference in stopped else f"{type(error).__name__}"
                if not report_outcome(job, code, reference in stopped, elapsed, report, via=", ray"):
                    failed.append(job)
    except KeyboardInterrupt:
        for reference, (job, _started) in running.items():
            cancel(ray, reference, job)
        # wait (bounded) until each task has stopped its run: its checkpoint is the resume point
        ray.wait(list(running), num_returns=len(running), timeout=GRACE_S + 10)
        raise
    return failed


def cancel(ray: Any, reference: Any, job: Job) -> None:
    """Ask a job's task to stop its run: the stop file (polled by the task), then ``ray.cancel``
    (which also removes a task that has not started yet)."""
    job.folder.mkdir(parents=True, exist_ok=True)
    (job.folder / STOP_FILE).touch()
    ray.cancel(reference)
