"""scripts/bench_ros_overhead.py works end to end with a tiny step count (a check of the script, not a timing)."""

from __future__ import annotations

import importlib.util
import math
import os
import re
import sys
import time
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]


def load_bench() -> Any:
    spec = importlib.util.spec_from_file_location("bench_ros_overhead", ROOT / "scripts" / "bench_ros_overhead.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench_ros_overhead"] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_process_cpu_counts_this_process_busy_time() -> None:
    bench = load_bench()
    before = bench.process_cpu_s(os.getpid())
    until = time.process_time() + 0.2
    while time.process_time() < until:
        pass
    assert 0.1 <= bench.process_cpu_s(os.getpid()) - before < 5.0


def test_the_overhead_subtracts_the_in_node_physics_and_falls_back_to_the_raw_baseline() -> None:
    """Code that reports no physics (an older checkout's sim) is measured against the raw baseline."""
    bench = load_bench()
    reported = bench.Round(steps=100, sim_ms=1.6, policy_ms=0.4, raw_ms=1.0, steps_per_s=400.0, physics_ms=1.3)
    assert reported.overhead_ms == pytest.approx(1.6 - 1.3 + 0.4)
    older = bench.Round(steps=100, sim_ms=1.6, policy_ms=0.4, raw_ms=1.0, steps_per_s=400.0, physics_ms=math.nan)
    assert older.overhead_ms == pytest.approx(1.6 - 1.0 + 0.4)


def check_figures(out: str, num_sims: int, per_process: int) -> re.Match[str]:
    """The run's header names its sims, and its row of medians is finite and adds up; returns the row."""
    assert f"{num_sims} sim(s) x[{per_process}] per process" in out
    row = re.search(r"^this" + r"\s+(\S+)" * 6 + "$", out, re.MULTILINE)
    assert row is not None, out
    sim, physics, beyond, policy, total, rate = (float(v) for v in row.groups())
    assert all(math.isfinite(v) for v in (sim, physics, beyond, policy, total, rate)), out
    assert sim > physics > 0 and policy > 0 and rate > 0, out
    assert beyond == pytest.approx(sim - physics, abs=2e-3) and total == pytest.approx(beyond + policy, abs=2e-3), out
    return row


@pytest.mark.dds
@pytest.mark.timeout(240)
@pytest.mark.parametrize(("num_sims", "per_process"), [(2, 1), (2, 2)])
def test_a_tiny_run_prints_finite_per_step_figures(
    capsys: pytest.CaptureFixture[str], num_sims: int, per_process: int
) -> None:
    """(2, 2): both sims in one batched process, read through its step batch. One sim in a process of its own is
    the stall-guard test's run."""
    bench = load_bench()
    steps = 40 if per_process == 1 else 300  # a batch costs ~0.2 ms of policy CPU per env step: > 1 tick of 10 ms
    argv = ["--env-id", "FetchReach-v4", "--steps", str(steps), "--rounds", "1", "--num-sims", str(num_sims),
            "--envs-per-process", str(per_process)]  # fmt: skip
    assert bench.main(argv) == 0
    check_figures(capsys.readouterr().out, num_sims, per_process)


@pytest.mark.dds
@pytest.mark.timeout(240)
def test_a_round_longer_than_the_stall_guard_is_measured(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A round's guard is on progress, not a fixed budget (a fixed 90 s would end ``--steps 60000`` at x4, ~130 s
    of stepping, with "the sims applied too few commands"): here a round of several seconds passes a 2 s guard,
    since the diagnostics (every 0.1 s) keep showing new commands. Its one sim's figures are finite and add up."""
    bench = load_bench()
    monkeypatch.setattr(bench, "STALL_TIMEOUT_S", 2.0)
    steps = 2000  # a few hundred steps/s on a 2-core AVX2 EPYC: a round of several seconds
    argv = ["--env-id", "FetchReach-v4", "--steps", str(steps), "--rounds", "1", "--num-sims", "1"]
    assert bench.main(argv) == 0
    out = capsys.readouterr().out
    row = check_figures(out, 1, 1)
    assert steps / float(row.group(6)) > 2.0, f"the round must outlast the guard to test it: {out}"


def test_the_policy_module_is_found_in_old_and_new_checkouts(tmp_path: Path) -> None:
    """``--baseline-root`` starts the policy module the given checkout has: ``pher_learner_node/policy/node.py``,
    or ``pher_learner_node/policy_node.py`` in an older one (a missing module would end the run with "a node
    process exited early")."""
    bench = load_bench()
    assert bench.policy_module(ROOT) == "pher_learner_node.policy.node"
    old = tmp_path / "old" / "pher_learner_node"
    old.mkdir(parents=True)
    (old / "policy_node.py").write_text("")
    assert bench.policy_module(tmp_path / "old") == "pher_learner_node.policy_node"


def test_a_sample_waits_for_every_sims_diagnostics() -> None:
    """A sample waits for a fresh diagnostics message of every sim: with two sims, a burst of the first sim's
    diagnostics would make two samples milliseconds apart whose step sums differ by the second sim's whole period
    while the processes' CPU has not moved (a tiny run would print "sim 0.000 ... policy 0.000 ms CPU/step")."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    bench = load_bench()
    harness = bench.Harness(["a", "b"], bench.default_actor_tensors((10, 3, 4), 0), False, False)
    try:
        harness._pids = {"sim0": os.getpid()}

        def report(sim: str, commands: int) -> None:
            status = DiagnosticStatus(hardware_id=sim, values=[KeyValue(key="commands_applied", value=str(commands)),
                                                               KeyValue(key="physics_cpu_s", value="0.0")])  # fmt: skip
            harness._on_diagnostics(DiagnosticArray(status=[status]))

        report("b", 10)
        report("a", 10)  # every sim reported: a sample
        report("a", 11)  # only the first sim again: no sample
        report("b", 60)
        report("a", 12)  # both again: the next sample
        assert [sample[0] for sample in harness.samples] == [20, 72]
    finally:
        harness.close()


def _children(pid: int) -> list[int]:
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                status = Path(f"/proc/{entry}/status").read_text()
            except OSError:
                continue
            if f"\nPPid:\t{pid}\n" in status:
                out.append(int(entry))
    return out


def _describe(pid: int) -> str:
    """A lingering process: its command line, state and kernel stack (what it waits for)."""
    parts = []
    for name in ("cmdline", "status", "stack"):
        try:
            text = Path(f"/proc/{pid}/{name}").read_text(errors="replace")
        except OSError as error:
            text = str(error)
        parts.append(text.replace("\0", " ")[:600] if name != "status" else text.split("\nVmPeak")[0])
    return "\n".join(parts)


@pytest.mark.dds
@pytest.mark.timeout(180)
def test_the_nodes_never_outlive_a_killed_benchmark(tmp_path: Path) -> None:
    """The sim and policy die with a killed benchmark, on SIGTERM and even on SIGKILL, so they never go on in
    lockstep at full speed beside every later benchmark on the host."""
    import signal
    import subprocess

    from tests.harness.processes import alive
    from tests.harness.waiting import wait_for

    bench = subprocess.Popen(
        [sys.executable, str(ROOT / "scripts" / "bench_ros_overhead.py"), "--env-id", "FetchReach-v4",
         "--steps", "300", "--rounds", "1"],  # the raw baseline first (~0.3 s), then the nodes (seconds to start)
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT,
    )  # fmt: skip
    nodes: list[int] = []
    try:
        wait_for(lambda: len(_children(bench.pid)) >= 2, 120.0, "the benchmark's sim and policy", interval=0.1)
        nodes = _children(bench.pid)
        bench.send_signal(signal.SIGKILL)
        assert bench.wait(timeout=10) == -signal.SIGKILL, "the benchmark ended before it was killed"
        # SIGTERM: a node stops within 2 s, its teardown watchdog ends it by 5.5 s
        wait_for(
            lambda: not any(alive(pid) for pid in nodes), 30.0, "every node ends after the benchmark's SIGKILL",
            describe=lambda: [_describe(pid) for pid in nodes if alive(pid)], interval=0.2,
        )  # fmt: skip
    finally:
        if bench.poll() is None:
            bench.kill()
        for pid in [*nodes, *_children(bench.pid)]:  # orphans (the failure) are no children of the bench any more
            if alive(pid):
                os.kill(pid, signal.SIGKILL)
