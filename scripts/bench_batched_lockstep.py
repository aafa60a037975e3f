#!/usr/bin/env python3
"""What one message for N envs would cost: a lockstep probe with batched step and command messages.

A benchmark for a design decision (fewer messages per env step to cut the ROS overhead), not the stack:
the contract today has one step message and one command per env step. This probe runs, as three real DDS processes:

- a *sim* process with N real MuJoCo envs (``pher_sim_node.envs.make_env``) that publishes one
  ``Float64MultiArray`` per round holding every env's current step record (labels ``<k>/<segment>``,
  the step layout of :mod:`pher_msgs_py.fast_codec` per env), waits directly for one command message
  (labels ``<k>/episode``, ``<k>/step``, ``<k>/action``), steps every env with its action (resetting
  at episode ends), and publishes the next round;
- a *policy* process that waits directly for a step message, decodes it, runs the default actor
  (``NumpyActor``, 3×256) on the N rows with Gaussian and random exploration, and publishes the command;
- a *reader* process that takes every step message (as the learner does; its CPU is not counted).

Each process times its own CPU (``time.process_time``: every thread, DDS included) over the same
``--rounds`` rounds after ``--warmup``; the sim also times its ``env.step``/``env.reset`` calls by thread
CPU. Per env step (rounds × N):

    sim overhead = (sim process CPU - physics CPU) / env steps;   policy = policy CPU / env steps

It leaves out what the real nodes do besides (the lockstep state machine and validation per command,
closing and step-0 records, diagnostics, tools' topics), so compare its N = 1 row with
``bench_ros_overhead.py`` (the real nodes) before reading its N > 1 rows as a forecast.

    python scripts/bench_batched_lockstep.py [--envs 1 2 4 8] [--rounds 3000] [--env-id FetchPush-v4]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

STEPS_TOPIC = "/pher_bench_batch/steps"
COMMANDS_TOPIC = "/pher_bench_batch/commands"
RESEND_S = 1.0
"""The sim re-sends its round after this long without a command (start-up: a reader may match late)."""


def _layouts(envs: int, sizes: Any) -> tuple[Any, Any, int, int]:
    """CDR prefixes of the batched step and command messages, and doubles per env in each."""
    from std_msgs.msg import MultiArrayDimension

    from pher_msgs_py.fast_codec import LayoutPrefix, command_segments, step_segments

    def prefix(segments: list[tuple[str, int]]) -> tuple[Any, int]:
        dims, offset = [], 0
        for k in range(envs):
            for label, size in segments:
                dims.append(MultiArrayDimension(label=f"{k}/{label}", size=size, stride=offset))
                offset += size
        return LayoutPrefix(dims, offset), offset // envs

    step_prefix, step_doubles = prefix(step_segments(sizes))
    command_prefix, command_doubles = prefix(command_segments(sizes.action))
    return step_prefix, command_prefix, step_doubles, command_doubles


def _node(name: str) -> Any:
    import rclpy
    from rclpy.node import Node

    rclpy.init()
    return Node(name, start_parameter_services=False)


def run_sim(args: argparse.Namespace) -> dict[str, float]:
    import numpy as np
    from std_msgs.msg import Float64MultiArray

    from pher_msgs_py import qos_profiles
    from pher_sim_node.direct import DirectReader
    from pher_sim_node.envs import make_env, segment_sizes

    envs = [make_env(args.env_id) for _ in range(args.envs)]
    observations = [env.reset(seed=args.seed + k)[0] for k, env in enumerate(envs)]
    sizes = segment_sizes(envs[0])
    step_prefix, command_prefix, _step_doubles, command_doubles = _layouts(args.envs, sizes)
    node = _node("bench_batch_sim")
    publisher = node.create_publisher(Float64MultiArray, STEPS_TOPIC, qos_profiles.STEP_QOS)
    reader: DirectReader[Float64MultiArray] = DirectReader(node, Float64MultiArray, COMMANDS_TOPIC,
                                                           qos_profiles.COMMAND_QOS, raw=True)  # fmt: skip
    while publisher.get_subscription_count() < 2:  # the policy and the reader
        time.sleep(0.05)
    episodes, steps = [0] * args.envs, [0] * args.envs
    actions = [np.zeros(sizes.action) for _ in envs]
    rewards, flags = [0.0] * args.envs, [(0.0, 0.0, 0.0)] * args.envs

    def encode() -> bytes:
        parts = []
        for k in range(args.envs):
            o = observations[k]
            parts.append(np.concatenate(([episodes[k], steps[k]], o["observation"], o["achieved_goal"],
                                         o["desired_goal"], actions[k], [rewards[k], *flags[k]])))  # fmt: skip
        return bytes(step_prefix.data + np.concatenate(parts).tobytes())

    message = encode()
    publisher.publish(message)
    rounds, physics, cpu_start, physics_start, wall_start = 0, 0.0, 0.0, 0.0, 0.0
    while rounds < args.warmup + args.rounds:
        if not reader.wait(RESEND_S):
            publisher.publish(message)
            continue
        raw = reader.take()
        if raw is None or not command_prefix.matches(raw):
            continue
        data = np.frombuffer(raw, dtype=np.float64, offset=len(command_prefix.data)).reshape(args.envs, command_doubles)
        for k, env in enumerate(envs):
            start = time.thread_time()
            observation, reward, terminated, truncated, info = env.step(data[k, 2:])
            if terminated or truncated:
                observation, _info = env.reset()
            physics += time.thread_time() - start
            done = terminated or truncated
            observations[k], actions[k], rewards[k] = observation, data[k, 2:], float(reward)
            flags[k] = (float(terminated), float(truncated), float(info.get("is_success", 0.0)))
            episodes[k], steps[k] = (episodes[k] + 1, 0) if done else (episodes[k], steps[k] + 1)
        message = encode()
        publisher.publish(message)
        rounds += 1
        if rounds == args.warmup:
            cpu_start, physics_start, wall_start = time.process_time(), physics, time.perf_counter()
    return {"cpu_s": time.process_time() - cpu_start, "physics_s": physics - physics_start,
            "wall_s": time.perf_counter() - wall_start}  # fmt: skip


def run_policy(args: argparse.Namespace) -> dict[str, float]:
    import numpy as np
    import torch
    from std_msgs.msg import Float64MultiArray

    from pher_learner_node.agent.policy import ActorPolicy
    from pher_learner_node.config import LearnerConfig
    from pher_learner_node.episode import EpisodeDims
    from pher_learner_node.policy.numpy_actor import NumpyActor
    from pher_msgs_py import qos_profiles
    from pher_sim_node.direct import DirectReader
    from pher_sim_node.envs import make_env, segment_sizes

    probe = make_env(args.env_id)
    sizes = segment_sizes(probe)
    probe.close()
    torch.manual_seed(args.seed)
    config = LearnerConfig()
    actor = NumpyActor.from_policy(ActorPolicy(config.network, EpisodeDims(sizes.observation, sizes.goal, sizes.action),
                                   config.exploration, config.ddpg.observation_clip))  # fmt: skip
    rng = np.random.default_rng(args.seed)
    step_prefix, command_prefix, step_doubles, _command_doubles = _layouts(args.envs, sizes)
    observation = slice(2, 2 + sizes.observation)
    goal_start = 2 + sizes.observation + sizes.goal
    goal = slice(goal_start, goal_start + sizes.goal)
    node = _node("bench_batch_policy")
    publisher = node.create_publisher(Float64MultiArray, COMMANDS_TOPIC, qos_profiles.COMMAND_QOS)
    reader: DirectReader[Float64MultiArray] = DirectReader(node, Float64MultiArray, STEPS_TOPIC,
                                                           qos_profiles.STEP_QOS, raw=True)  # fmt: skip
    rounds, cpu_start = 0, 0.0
    while rounds < args.warmup + args.rounds + 1:  # the last round's step message ends the window
        reader.wait(None)
        raw = reader.take()
        if raw is None or not step_prefix.matches(raw):
            continue
        rounds += 1
        if rounds == args.warmup + 1:
            cpu_start = time.process_time()
        data = np.frombuffer(raw, dtype=np.float64, offset=len(step_prefix.data)).reshape(args.envs, step_doubles)
        action = actor(data[:, observation], data[:, goal]).astype(np.float64)
        action += config.exploration.noise_eps * rng.standard_normal(action.shape)
        np.clip(action, -1.0, 1.0, out=action)
        random = rng.random(args.envs) < config.exploration.random_eps
        action[random] = rng.uniform(-1.0, 1.0, (int(random.sum()), sizes.action))
        body = np.concatenate((data[:, :2], action), axis=1)
        publisher.publish(command_prefix.data + body.tobytes())
    return {"cpu_s": time.process_time() - cpu_start}


def run_reader(_args: argparse.Namespace) -> dict[str, float]:
    from std_msgs.msg import Float64MultiArray

    from pher_msgs_py import qos_profiles
    from pher_sim_node.direct import DirectReader

    node = _node("bench_batch_reader")
    reader: DirectReader[Float64MultiArray] = DirectReader(node, Float64MultiArray, STEPS_TOPIC,
                                                           qos_profiles.STEP_QOS, raw=True)  # fmt: skip
    while True:  # killed by the parent
        reader.wait(1.0)
        while reader.take() is not None:
            pass


def measure(args: argparse.Namespace, envs: int) -> tuple[float, float, float, float]:
    """(sim overhead, physics, policy, env steps/s) in ms CPU per env step, for N = ``envs``."""
    child = [sys.executable, str(Path(__file__).resolve()), "--env-id", args.env_id, "--envs", str(envs),
             "--rounds", str(args.rounds), "--warmup", str(args.warmup), "--seed", str(args.seed)]  # fmt: skip
    environment = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    reader = subprocess.Popen([*child, "--role", "reader"], env=environment, stdout=subprocess.DEVNULL)
    policy = subprocess.Popen([*child, "--role", "policy"], env=environment, stdout=subprocess.PIPE, text=True)
    sim = subprocess.Popen([*child, "--role", "sim"], env=environment, stdout=subprocess.PIPE, text=True)
    try:
        sim_out, _ = sim.communicate(timeout=args.timeout_s)
        policy_out, _ = policy.communicate(timeout=30)
    finally:
        for process in (reader, policy, sim):  # the reader runs until killed; the others only on a failure
            if process.poll() is None:
                process.kill()
                process.wait(timeout=10)
    if sim.returncode or policy.returncode:
        raise RuntimeError(f"a probe process failed (sim {sim.returncode}, policy {policy.returncode})")
    sim_result, policy_result = json.loads(sim_out.splitlines()[-1]), json.loads(policy_out.splitlines()[-1])
    env_steps = args.rounds * envs
    sim_ms = (sim_result["cpu_s"] - sim_result["physics_s"]) / env_steps * 1e3
    return sim_ms, sim_result["physics_s"] / env_steps * 1e3, policy_result["cpu_s"] / env_steps * 1e3, \
        env_steps / sim_result["wall_s"]  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env-id", default="FetchPush-v4")
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 2, 4, 8], help="envs per message (N)")
    parser.add_argument("--rounds", type=int, default=3000, help="measured rounds (one message each way)")
    parser.add_argument("--warmup", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout-s", type=float, default=900.0)
    parser.add_argument("--role", choices=("sim", "policy", "reader"), default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.rounds < 1 or args.warmup < 1 or min(args.envs) < 1:
        parser.error("--rounds, --warmup and every --envs must be >= 1")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if args.role is not None:
        if len(args.envs) != 1:
            parser.error("a probe process takes one --envs")
        args.envs = args.envs[0]
        print(json.dumps({"sim": run_sim, "policy": run_policy, "reader": run_reader}[args.role](args)), flush=True)
        return 0
    if "ROS_DOMAIN_ID" not in os.environ:
        from tests.harness.domain import reserve_domain_id

        os.environ["ROS_DOMAIN_ID"] = str(reserve_domain_id())
    print(f"bench_batched_lockstep: {args.env_id}, {args.rounds} rounds per N after {args.warmup}, "
          f"load average {os.getloadavg()[0]:.1f}")  # fmt: skip
    print(f"{'N':>3}{'sim - physics':>15}{'physics':>9}{'policy':>9}{'ROS overhead':>14}{'env steps/s':>13}"
          "   (ms CPU per env step)")  # fmt: skip
    for envs in args.envs:
        sim_ms, physics_ms, policy_ms, rate = measure(args, envs)
        print(f"{envs:>3}{sim_ms:>15.3f}{physics_ms:>9.3f}{policy_ms:>9.3f}{sim_ms + policy_ms:>14.3f}{rate:>13.0f}",
              flush=True)  # fmt: skip
    print("ROS overhead = (sim CPU - its env.step/reset CPU) + policy CPU, per env step (the stack's target <= 0.5 ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
