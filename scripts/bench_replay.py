#!/usr/bin/env python3
"""Benchmark the learner update per replay mode (a script that prints figures, not a test).

A 1e6-transition buffer is filled with FetchPush-shaped episodes (obs 25, goal 3, action 4,
T = 50; random data, the real FetchPush ``compute_reward``). For each mode it times
``--updates`` learner updates at ``--batch-size`` and splits each update into sampling
(draw + relabel + reward), the DDPG step, and the priority update (medians per update). The FLOP floor counts the
matmuls of one update, 2 B (4 M_actor + 7 M_critic) with M = multiply-adds per sample of one
forward pass (target actor + target critic + critic fwd/bwd + actor fwd/bwd through the critic),
at ``--peak-gflops`` (facts.md: 330 GFLOP/s fp32 on 2 AVX-512 cores → ≈2.4 ms for 3x256, B=256).

It also measures a *GEMM floor*: the matrix products one update needs (forward, input-gradient and
weight-gradient products of every layer pass, with the update's shapes), run back to back as bare
``torch.mm`` calls into preallocated outputs at the same thread count. No implementation of the update
built on this BLAS can be faster; ``x gemm`` is the update time over it.

    python scripts/bench_replay.py --updates 200 --threads 2
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import torch

from pher_learner_node.config import DDPGConfig, LearnerConfig, NetworkConfig, ReplayConfig, ReplayMode
from pher_learner_node.episode import Episode, EpisodeDims
from pher_learner_node.learner_core import LearnerCore
from pher_learner_node.rollout import make_env

DIMS = EpisodeDims(observation=25, goal=3, action=4)
STEPS = 50


def flop_floor_ms(network: NetworkConfig, batch: int, peak_gflops: float) -> float:
    def macs(inputs: int, outputs: int) -> int:
        width, total = inputs, 0
        for _ in range(network.hidden_layers):
            total += width * network.hidden_size
            width = network.hidden_size
        return total + width * outputs

    actor = macs(DIMS.observation + DIMS.goal, DIMS.action)
    critic = macs(DIMS.observation + DIMS.goal + DIMS.action, 1)
    flops = 2 * batch * (4 * actor + 7 * critic)
    return flops / (peak_gflops * 1e9) * 1e3


def gemm_shapes(network: NetworkConfig, batch: int) -> list[tuple[int, int, int]]:
    """(m, k, n) of every matrix product of one update (m x k times k x n)."""

    def layers(inputs: int, outputs: int) -> list[tuple[int, int]]:
        widths = [inputs] + [network.hidden_size] * network.hidden_layers + [outputs]
        return list(itertools.pairwise(widths))

    actor = layers(DIMS.observation + DIMS.goal, DIMS.action)
    critic = layers(DIMS.observation + DIMS.goal + DIMS.action, 1)

    def forward(net: list[tuple[int, int]]) -> list[tuple[int, int, int]]:
        return [(batch, i, o) for i, o in net]

    def input_grads(net: list[tuple[int, int]], first: bool) -> list[tuple[int, int, int]]:
        return [(batch, o, i) for j, (i, o) in enumerate(net) if first or j > 0]

    def weight_grads(net: list[tuple[int, int]]) -> list[tuple[int, int, int]]:
        return [(o, batch, i) for i, o in net]

    return (
        forward(actor) + forward(critic)  # targets
        + forward(critic) + weight_grads(critic) + input_grads(critic, first=False)  # critic step
        + forward(actor) + forward(critic) + input_grads(critic, first=True)  # actor step: Q(x, π(x))
        + weight_grads(actor) + input_grads(actor, first=False)
    )  # fmt: skip


def gemm_floor_ms(network: NetworkConfig, batch: int, repeats: int = 200) -> float:
    """Median time of one update's matrix products as bare ``torch.mm`` calls."""
    operands = [(torch.randn(m, k), torch.randn(k, n), torch.empty(m, n)) for m, k, n in gemm_shapes(network, batch)]
    times = []
    for i in range(repeats + 20):
        start = time.perf_counter()
        for a, b, out in operands:
            torch.mm(a, b, out=out)
        if i >= 20:
            times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


def fill(core: LearnerCore, rng: np.random.Generator, episodes: int) -> None:
    for _ in range(episodes):
        achieved = rng.uniform(1.0, 1.5, size=(STEPS + 1, DIMS.goal))
        desired = np.repeat(rng.uniform(1.0, 1.5, size=(1, DIMS.goal)), STEPS, axis=0)
        episode = Episode(
            observation=rng.standard_normal((STEPS + 1, DIMS.observation)),
            achieved_goal=achieved,
            desired_goal=desired,
            action=rng.uniform(-1, 1, size=(STEPS, DIMS.action)),
            reward=-np.ones(STEPS),
            is_success=np.zeros(STEPS),
        )
        core.replay.add_episode(episode)  # normalizer updates are not what we time


def bench(mode: ReplayMode, args: argparse.Namespace, compute_reward: object) -> dict[str, float]:
    network = NetworkConfig(hidden_size=args.hidden_size, hidden_layers=args.hidden_layers)
    config = LearnerConfig(
        replay=ReplayConfig(mode=mode, capacity_transitions=args.capacity),
        network=network,
        ddpg=DDPGConfig(batch_size=args.batch_size),
    )
    core = LearnerCore(config, DIMS, STEPS, compute_reward, seed=0)  # type: ignore[arg-type]
    fill(core, np.random.default_rng(0), args.capacity // STEPS)
    replay, agent = core.replay, core.agent
    sample_s: list[float] = []
    ddpg_s: list[float] = []
    priority_s: list[float] = []
    for i in range(args.warmup + args.updates):
        t0 = time.perf_counter()
        batch = replay.sample(args.batch_size, beta=0.5)
        t1 = time.perf_counter()
        _, td = agent.update(batch)
        t2 = time.perf_counter()
        replay.update_priorities(batch, td)
        t3 = time.perf_counter()
        if (i + 1) % config.ddpg.target_update_interval == 0:
            agent.update_targets()
        if i >= args.warmup:
            sample_s.append(t1 - t0)
            ddpg_s.append(t2 - t1)
            priority_s.append(t3 - t2)
    # medians: robust to the preemption spikes of a shared machine
    sample, ddpg, priority = (1e3 * float(np.median(x)) for x in (sample_s, ddpg_s, priority_s))
    total = sample + ddpg + priority
    return {
        "update_ms": total,
        "updates_per_s": 1e3 / total,
        "sample_ms": sample,
        "ddpg_ms": ddpg,
        "priority_ms": priority,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--modes", nargs="+", default=[m.value for m in ReplayMode])
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--hidden-size", type=int, default=256)
    parser.add_argument("--hidden-layers", type=int, default=3)
    parser.add_argument("--capacity", type=int, default=1_000_000)
    parser.add_argument("--updates", type=int, default=200)
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--peak-gflops", type=float, default=330.0)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    compute_reward = make_env("FetchPush-v4").unwrapped.compute_reward  # type: ignore[attr-defined]
    network = NetworkConfig(hidden_size=args.hidden_size, hidden_layers=args.hidden_layers)
    floor = flop_floor_ms(network, args.batch_size, args.peak_gflops)
    gemm = gemm_floor_ms(network, args.batch_size)
    flops = sum(2 * m * k * n for m, k, n in gemm_shapes(network, args.batch_size))
    print(f"batch {args.batch_size}, {args.hidden_layers}x{args.hidden_size}, buffer {args.capacity:.0e}, "
          f"{args.threads} torch threads; FLOP floor {floor:.2f} ms/update at {args.peak_gflops:.0f} GFLOP/s; "
          f"GEMM floor {gemm:.2f} ms ({flops / 1e9:.2f} GFLOP of products at {flops / gemm / 1e6:.0f} GFLOP/s)")  # fmt: skip
    header = (
        f"{'mode':<14}{'updates/s':>10}{'update ms':>11}{'x floor':>9}{'x gemm':>8}{'sample ms':>11}{'ddpg ms':>9}"
        f"{'prio ms':>9}{'sample %':>10}{'prio %':>8}"
    )
    print(header)
    results = {}
    for name in args.modes:
        r = bench(ReplayMode(name), args, compute_reward)
        results[name] = r
        print(
            f"{name:<14}{r['updates_per_s']:>10.1f}{r['update_ms']:>11.2f}{r['update_ms'] / floor:>9.2f}"
            f"{r['update_ms'] / gemm:>8.2f}"
            f"{r['sample_ms']:>11.2f}{r['ddpg_ms']:>9.2f}{r['priority_ms']:>9.3f}"
            f"{100 * r['sample_ms'] / r['update_ms']:>9.1f}%{100 * r['priority_ms'] / r['update_ms']:>7.1f}%"
        )
    for name in ("pher", "pher_weighted"):
        if name in results and "uniform" in results:
            r, u = results[name], results["uniform"]
            extra = r["sample_ms"] + r["priority_ms"] - u["sample_ms"]
            print(
                f"{name}: prioritized sampling + priority updates cost {extra:.2f} ms/update beyond uniform "
                f"sampling = {100 * extra / r['update_ms']:.1f}% of its update"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
