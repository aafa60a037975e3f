#!/usr/bin/env python3
"""CPU the ROS path costs per env step beyond the physics, from /proc (a benchmark, not a test).

It starts what the stack runs for one training sim: a lockstep ``pher_sim_node`` process and a
``pher_learner_node.policy.node`` process serving it, and (like the learner node) this process
subscribes to the step stream too (``--no-learner-reader`` drops it). It publishes actor weights of the
default network, so the policy acts with its actor (exploration noise included), as it does in training.

Per round, once the processes are serving, it reads ``utime + stime`` of each from ``/proc/<pid>/stat``
at two ``/diagnostics`` messages of the first sim, ``--steps`` applied commands apart (``commands_applied``
summed over the sims, so start-up is excluded). Each sim also reports ``physics_cpu_s``, the thread CPU
of its own ``env.step`` and ``env.reset`` calls over the same steps. Then, per env step:

    sim overhead    = (sim processes' CPU - their physics CPU) / steps
    policy          = policy process CPU / steps
    ROS overhead    = sim overhead + policy                   (the stack's target: <= 0.5 ms)

Before each round it also times, in this process, ``env.step`` (and the resets at episode ends) of the
same env with actions of the same actor and exploration (the ``raw`` column). That baseline is
used for code whose sims do not report their physics (``--baseline-root`` of an older checkout); it varies
by 0.3 ms between rounds on a Zen 4 EPYC (0.91-1.23 ms), so the in-node physics is the measure.
``--num-sims N`` runs N sim processes served by the one policy, as run_stack does (its default is 2): the
policy then acts for the sims' steps in batches.

``--envs-per-process K [K ...]`` packs the sims K to a process (one step batch and one command batch per
round, :mod:`pher_msgs_py.batch`; the learner reader then reads the batches); several values run in turn
in every round, so 1 (a process per sim) and 4 come from one run on the same loaded machine:

    python scripts/bench_ros_overhead.py --num-sims 4 --envs-per-process 1 4 --rounds 3

``--baseline-root DIR`` runs every round twice, once with the nodes' code from DIR (another checkout,
e.g. the main branch) and once from this one, alternating, so before and after come from one run on
the same loaded machine. ``--sim-param name:=value`` (repeatable) passes parameters to the sim nodes
(a node ignores parameters it does not declare); ``--tools-reader`` also subscribes joint_states and clock.
Medians over ``--rounds`` are printed. Process CPU counts every thread (DDS threads included); /proc
ticks are 10 ms, so use a few thousand steps.

    python scripts/bench_ros_overhead.py [--env-id FetchPush-v4] [--steps 3000] [--rounds 3] [--num-sims 2]
    python scripts/bench_ros_overhead.py --baseline-root /work/main --rounds 3
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pher_learner_node.stack.supervisor import die_with_parent  # SIGTERM to the nodes when the benchmark dies
from pher_msgs_py.ros_messages import to_msg

ROOT = Path(__file__).resolve().parents[1]

CLOCK_TICKS_PER_S = os.sysconf("SC_CLK_TCK")
READY_TIMEOUT_S = 90.0
STALL_TIMEOUT_S = 30.0
"""Once commands flow, a round fails only when no sample shows progress for this long (it has no time budget)."""
DIAGNOSTICS_PERIOD_S = 0.1
"""The sims' diagnostics period in the benchmark: the other sims' counters are at most this old at a sample."""


def process_cpu_s(pid: int) -> float:
    """``utime + stime`` of a process (all its threads), in seconds, from ``/proc/<pid>/stat``."""
    with open(f"/proc/{pid}/stat") as handle:
        fields = handle.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS_PER_S  # fields 14 and 15 of proc(5)


@dataclass(frozen=True)
class Round:
    """One measurement of one code version: CPU per applied env step, in ms."""

    steps: int
    sim_ms: float
    policy_ms: float
    raw_ms: float
    """raw env.step CPU, measured in this process just before the nodes ran"""
    steps_per_s: float
    physics_ms: float
    """the sims' own env.step/env.reset thread CPU over the same steps (NaN: code that does not report it)"""

    @property
    def overhead_ms(self) -> float:
        """Sim CPU beyond the physics (the in-node physics where reported, else the raw baseline) + policy."""
        physics = self.raw_ms if math.isnan(self.physics_ms) else self.physics_ms
        return self.sim_ms - physics + self.policy_ms


def default_actor_tensors(sizes: tuple[int, int, int], seed: int) -> dict[str, Any]:
    """The tensors a learner publishes, for a freshly initialized actor of the default network."""
    import torch

    from pher_learner_node.agent.policy import ActorPolicy
    from pher_learner_node.config import LearnerConfig
    from pher_learner_node.episode import EpisodeDims

    torch.manual_seed(seed)
    config = LearnerConfig()
    policy = ActorPolicy(config.network, EpisodeDims(*sizes), config.exploration, config.ddpg.observation_clip)
    tensors: dict[str, Any] = {f"actor.{k}": v.numpy().copy() for k, v in policy.actor.state_dict().items()}
    tensors.update({k: v.copy() for k, v in policy.statistics.items()})
    return tensors


def raw_step_cpu_s(env_id: str, steps: int, tensors: dict[str, Any], seed: int) -> float:
    """Thread CPU of ``steps`` env.step calls (and the resets at episode ends) of the sim's own env, with the
    policy core's training actions (actor + exploration) chosen outside the timed part."""
    import numpy as np

    from pher_learner_node.config import LearnerConfig
    from pher_learner_node.policy.core import PolicyCore, PolicyMode
    from pher_msgs_py import WeightsPayload
    from pher_sim_node.config import SimConfig
    from pher_sim_node.core import SimCore

    core = SimCore(SimConfig(env_id=env_id, seed=seed))  # only its env is stepped here, by hand
    env = core.env
    policy = PolicyCore(LearnerConfig(), seed)
    policy.add_sim(core.spec, PolicyMode.TRAIN)
    if not policy.load_payload(WeightsPayload(1, tensors)):
        raise RuntimeError("the policy core rejected the benchmark's weights")
    record = core.current
    cpu = 0.0
    for _ in range(steps):
        policy.on_step(core.spec.sim_id, to_msg(record), 0.0)
        ((_sim, command, _received),) = policy.act_pending()
        assert not isinstance(command, bytes)  # act_pending() without serialized=True returns the fields
        action = np.asarray(command.data, dtype=np.float64)[2:]
        start = time.thread_time()
        observation, _reward, terminated, truncated, _info = env.step(action)
        if terminated or truncated:
            observation, _info = env.reset()
        cpu += time.thread_time() - start
        record = replace(record, step=0 if terminated or truncated else record.step + 1,
                         observation=observation["observation"], desired_goal=observation["desired_goal"])  # fmt: skip
    core.close()
    return cpu


class Harness:
    """This process's node: publishes the weights, reads the sim's diagnostics, and reads the steps."""

    def __init__(self, sim_ids: list[str], tensors: dict[str, Any], learner_reader: bool, tools_reader: bool,
                 batch_ids: Sequence[str] = ()) -> None:  # fmt: skip
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray, UInt8MultiArray

        from pher_learner_node.learner.node import LEARNER_STEP_QOS
        from pher_msgs_py import WeightsPayload, qos_profiles, topics

        self.sim_ids = sim_ids
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node("bench_ros_overhead", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.weights = to_msg(WeightsPayload(1, tensors))
        self.weights_pub = self.node.create_publisher(
            UInt8MultiArray, topics.POLICY_WEIGHTS_TOPIC, qos_profiles.LATCHED_QOS
        )
        self.weights_pub.publish(self.weights)
        self.samples: list[tuple[int, float, dict[str, float]]] = []
        """(commands applied, physics CPU s) summed over the sims' latest diagnostics, and the processes' CPU"""
        self._latest: dict[str, tuple[int, float]] = {}
        self._fresh: set[str] = set()
        """Sims whose diagnostics arrived since the last sample."""
        self._pids: dict[str, int] = {}
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS_TOPIC, self._on_diagnostics, 10)
        self.steps_read = 0
        step_topics = [topics.step_topic(sim_id) for sim_id in sim_ids]
        step_topics += [topics.step_batch_topic(batch_id) for batch_id in batch_ids]
        for topic in step_topics if learner_reader else ():  # every per-sim and batch topic: unused ones cost nothing
            self.node.create_subscription(Float64MultiArray, topic, self._on_step, LEARNER_STEP_QOS, raw=True)
        for sim_id in sim_ids if tools_reader else ():  # a visualizer or `run_stack --record`: tools' topics read
            for topic, qos in ((topics.joint_states_topic(sim_id), qos_profiles.SENSOR_QOS),
                               (topics.clock_topic(sim_id), qos_profiles.CLOCK_QOS)):  # fmt: skip
                self.node.create_subscription(JointState if "joint" in topic else Clock, topic, self._on_step, qos,
                                              raw=True)  # fmt: skip

    def _on_step(self, _raw: bytes) -> None:
        self.steps_read += 1

    def _on_diagnostics(self, message: Any) -> None:
        """The latest counters of every sim; a sample (their sums and every process's CPU) at the first sim's."""
        for status in message.status:
            if status.hardware_id not in self.sim_ids or not self._pids:
                continue
            values = {kv.key: kv.value for kv in status.values}
            self._latest[status.hardware_id] = (int(values["commands_applied"]),
                                                float(values.get("physics_cpu_s", "nan")))  # fmt: skip
            self._fresh.add(status.hardware_id)
            # a sample only once every sim has reported since the last one: otherwise a burst of the first
            # sim's diagnostics gave two samples milliseconds apart whose step counts differed by another
            # sim's whole period while the processes' CPU (10 ms ticks) had not moved: 0.000 ms per step
            if status.hardware_id == self.sim_ids[0] and self._fresh >= set(self.sim_ids):
                self._fresh = set()
                cpu = {name: process_cpu_s(pid) for name, pid in self._pids.items()}
                cpu["wall"] = time.monotonic()
                latest = self._latest.values()
                self.samples.append((sum(a for a, _ in latest), sum(p for _, p in latest), cpu))

    def measure(self, pids: dict[str, int], steps: int, processes: list[subprocess.Popen[bytes]]) -> Round:
        """Wait until the sims apply commands, then sample CPU between two diagnostics ``steps`` apart."""
        self._pids, self.samples, self._latest, self._fresh = pids, [], {}, set()
        deadline = time.monotonic() + READY_TIMEOUT_S
        first: tuple[int, float, dict[str, float]] | None = None
        progressed: tuple[int, float, dict[str, float]] = (0, 0.0, {})
        while True:
            self.executor.spin_once(timeout_sec=0.1)
            if any(process.poll() is not None for process in processes):
                raise RuntimeError("a node process exited early")
            if time.monotonic() > deadline:
                raise TimeoutError(f"the sims applied too few commands: {self.samples[-1:] or 'no diagnostics'}")
            if first is None:
                if len(self.samples) >= 2 and self.samples[-1][0] > self.samples[-2][0] > 0:
                    first = progressed = self.samples[-1]  # commands flow: start here
                    deadline = time.monotonic() + READY_TIMEOUT_S
                continue
            last = self.samples[-1]
            if last[0] > progressed[0]:  # a stall guard, not a budget: a long round only needs progress
                progressed = last
                deadline = time.monotonic() + STALL_TIMEOUT_S
            if last[0] - first[0] >= steps:
                break
        self._pids = {}
        steps_measured = last[0] - first[0]

        def per_step_ms(prefix: str) -> float:
            names = [name for name in last[2] if name.startswith(prefix)]
            return sum(last[2][name] - first[2][name] for name in names) / steps_measured * 1e3

        steps_per_s = steps_measured / (last[2]["wall"] - first[2]["wall"])
        physics_ms = (last[1] - first[1]) / steps_measured * 1e3
        return Round(steps_measured, per_step_ms("sim"), per_step_ms("policy"), math.nan, steps_per_s, physics_ms)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.context.try_shutdown()


def policy_module(code_root: Path) -> str:
    """The policy node's module in ``code_root``: ``pher_learner_node.policy.node``, or in an older checkout
    without the ``policy`` subpackage ``pher_learner_node.policy_node``."""
    if (code_root / "pher_learner_node" / "policy" / "node.py").is_file():
        return "pher_learner_node.policy.node"
    return "pher_learner_node.policy_node"


def batch_ids_of(sim_ids: list[str], per_process: int) -> list[str]:
    return [f"bench_overhead_b{k}" for k in range(math.ceil(len(sim_ids) / per_process))]


def start_nodes(code_root: Path, env_id: str, sim_ids: list[str], seed: int, sim_params: list[str], log_dir: Path,
                tag: str, per_process: int = 1) -> dict[str, subprocess.Popen[bytes]]:  # fmt: skip
    """Sim processes (sim ``i`` seeded ``seed + i``; ``per_process`` envs each) and one policy serving them all."""
    env = dict(os.environ, PYTHONPATH=str(code_root), OPENBLAS_NUM_THREADS="1")  # as run_stack gives its nodes
    argvs = {}
    groups = [sim_ids[start : start + per_process] for start in range(0, len(sim_ids), per_process)]
    for index, (group, batch_id) in enumerate(zip(groups, batch_ids_of(sim_ids, per_process), strict=True)):
        process_id = group[0] if per_process == 1 else batch_id
        argvs[f"sim{index}"] = [
            sys.executable, "-m", "pher_sim_node", "--ros-args", "-r", f"__node:=sim_{process_id}",
            "-p", f"env_id:={env_id}", "-p", f"sim_id:={process_id}", "-p", f"seed:={seed + index * per_process}",
            "-p", f"diagnostics_period_s:={DIAGNOSTICS_PERIOD_S}",  # the samples pair the sims' counters closely
        ] + [item for param in sim_params for item in ("-p", param)]  # fmt: skip
        if per_process > 1:
            argvs[f"sim{index}"] += ["-p", f"batch_sim_ids:=[{','.join(group)}]"]
    argvs["policy"] = [sys.executable, "-m", policy_module(code_root), "--ros-args",
                       "-p", f"sim_ids:=[{','.join(sim_ids)}]", "-p", "eval_sim_ids:=[bench_overhead_eval]",
                       "-p", f"seed:={seed}", "-p", "wait_for_learner:=false"]  # no learner here  # fmt: skip
    processes = {}
    for name, argv in argvs.items():
        with open(log_dir / f"{tag}_{name}.log", "wb") as log:
            processes[name] = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                               cwd=code_root, env=env, preexec_fn=die_with_parent(os.getpid()))  # fmt: skip
    return processes


def stop_nodes(processes: dict[str, subprocess.Popen[bytes]]) -> None:
    for process in processes.values():
        if process.poll() is None:
            process.send_signal(2)
    for process in processes.values():
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def run(args: argparse.Namespace) -> dict[str, list[Round]]:
    from pher_sim_node.envs import make_env, segment_sizes

    probe = make_env(args.env_id)
    segments = segment_sizes(probe)
    probe.close()
    sizes = (segments.observation, segments.goal, segments.action)
    tensors = default_actor_tensors(sizes, args.seed)
    sim_ids = [f"bench_overhead_{index}" for index in range(args.num_sims)]
    batch_ids = batch_ids_of(sim_ids, min(args.envs_per_process))
    harness = Harness(sim_ids, tensors, not args.no_learner_reader, args.tools_reader, batch_ids)
    roots = {"this": ROOT} if args.baseline_root is None else {"baseline": args.baseline_root, "this": ROOT}
    cases = [(name, root, per) for per in args.envs_per_process for name, root in roots.items()]
    results: dict[str, list[Round]] = {}
    log_dir = Path(tempfile.mkdtemp(prefix="bench_ros_overhead_"))
    try:
        for index in range(args.rounds):
            for name, code_root, per in cases:
                label = name if len(args.envs_per_process) == 1 else f"{name} x{per}"
                raw = raw_step_cpu_s(args.env_id, args.steps, tensors, args.seed + index)
                processes = start_nodes(code_root, args.env_id, sim_ids, args.seed + index, args.sim_param, log_dir,
                                        f"{name}{index}x{per}", per)  # fmt: skip
                try:
                    measured = harness.measure({k: p.pid for k, p in processes.items()}, args.steps,
                                               list(processes.values()))  # fmt: skip
                finally:
                    stop_nodes(processes)
                result = replace(measured, raw_ms=raw / args.steps * 1e3)
                results.setdefault(label, []).append(result)
                print(f"  round {index} {label:8s} {result.steps:5d} steps  raw env.step {result.raw_ms:.3f}  "
                      f"sim {result.sim_ms:.3f} (physics {result.physics_ms:.3f})  policy {result.policy_ms:.3f} "
                      f"ms CPU/step  ({result.steps_per_s:.0f} steps/s)", flush=True)  # fmt: skip
    finally:
        harness.close()
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env-id", default="FetchPush-v4")
    parser.add_argument("--steps", type=int, default=3000, help="applied commands measured per round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--baseline-root", type=Path, default=None, help="another checkout to compare against")
    parser.add_argument("--sim-param", action="append", default=[], metavar="NAME:=VALUE")
    parser.add_argument("--num-sims", type=int, default=1, help="sim processes served by the one policy")
    parser.add_argument(
        "--envs-per-process",
        type=int,
        nargs="+",
        default=[1],
        metavar="K",
        help="sims per sim process (batched); several values run in turn each round",
    )
    parser.add_argument("--no-learner-reader", action="store_true", help="no second reader of the step stream")
    parser.add_argument("--tools-reader", action="store_true", help="also read joint_states and clock (as tools do)")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.rounds < 1 or args.num_sims < 1 or min(args.envs_per_process) < 1:
        parser.error("--steps, --rounds, --num-sims and --envs-per-process must be >= 1")
    if args.baseline_root is not None and not (args.baseline_root / "pher_sim_node").is_dir():
        parser.error(f"--baseline-root {args.baseline_root} has no pher_sim_node package")
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # the finally blocks stop the nodes
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if "ROS_DOMAIN_ID" not in os.environ:
        from tests.harness.domain import reserve_domain_id

        os.environ["ROS_DOMAIN_ID"] = str(reserve_domain_id())
    print(f"bench_ros_overhead: {args.env_id}, {args.num_sims} sim(s) x{args.envs_per_process} per process, {args.steps} steps x {args.rounds} rounds, "
          f"learner reader {'off' if args.no_learner_reader else 'on'}, tools reader {'on' if args.tools_reader else 'off'}, "
          f"sim params {args.sim_param or 'default'}, load average {os.getloadavg()[0]:.1f}")  # fmt: skip
    results = run(args)
    raw = statistics.median(r.raw_ms for rounds in results.values() for r in rounds)
    print(f"raw env.step in this process: {raw:.3f} ms CPU (median of every round; reference only)")
    print(f"{'code':<12}{'sim':>9}{'physics':>9}{'sim - physics':>15}{'policy':>9}{'ROS overhead':>14}{'steps/s':>9}"
          "   (ms CPU per env step, medians)")  # fmt: skip
    for name, rounds in results.items():
        sim = statistics.median(r.sim_ms for r in rounds)
        physics = statistics.median(r.physics_ms for r in rounds)
        policy = statistics.median(r.policy_ms for r in rounds)
        overhead = statistics.median(r.overhead_ms for r in rounds)
        rate = statistics.median(r.steps_per_s for r in rounds)
        beyond = sim - (raw if math.isnan(physics) else physics)
        note = "  (no physics reported: sim - raw)" if math.isnan(physics) else ""
        print(f"{name:<12}{sim:>9.3f}{physics:>9.3f}{beyond:>15.3f}{policy:>9.3f}{overhead:>14.3f}{rate:>9.0f}{note}")
    print(
        "ROS overhead = (sim processes' CPU - their own env.step/reset CPU) + policy process CPU, per env step "
        "(target <= 0.5 ms)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
