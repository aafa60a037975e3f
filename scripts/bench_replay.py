#!/usr/bin/env python3
"""Benchmark the learner update per replay mode (a script that prints figures, not a test).

A 1e6-transition buffer is filled with FetchPush-shaped episodes (obs 25, goal 3, action 4,
T = 50; random data, the real FetchPush ``compute_reward``). For each mode it times
``--updates`` learner updates at ``--batch-size`` and splits each update into sampling
(draw + relabel + reward), the DDPG step, and the priority update (medians per update). The FLOP floor counts the
matmuls of one update, 2 B (4 M_actor + 7 M_critic) with M = multiply-adds per sample of one
forward pass (target actor + target critic + critic fwd/bwd + actor fwd/bwd through the critic),
at ``--peak-gflops`` (about 330 GFLOP/s fp32 on 2 AVX-512 cores → ≈2.4 ms for 3x256, B=256).

It also measures a *GEMM floor* per ``ddpg.matmul_precision``: the matrix products one update needs
(forward, input-gradient and weight-gradient products of every layer pass, with the update's shapes),
run back to back as bare ``torch.mm`` calls into preallocated outputs at the same thread count, in
fp32, in bf32 (fp32 tensors, oneDNN bf16 GEMMs) and on bf16 tensors (AMX). No implementation of the
update in that arithmetic can be faster; ``x gemm`` is the update time over its own precision's floor
and ``x amx`` over the bf16 floor (what this CPU can do). On a CPU without native bf16 (no
AVX512-BF16 or AMX) only the fp32 floor is measured (bf16 is emulated there, ~60x slower, and bf32
is fp32), and both ratios are against it (the column reads ``x fp32``). ``--shapes`` prints GFLOP/s of the update's
main shapes per precision. Every (mode, precision) pair is timed in the same process, interleaved in
rounds, so old (fp32) and new (bf16) paths see the same machine load.

``--profile`` runs torch.profiler over the updates of the first mode and precision given and prints
where an update's time goes: sampling + relabelling, the normalizer, GEMMs, elementwise, optimizer,
the rest, and the priority update (docs/performance.md).

    python scripts/bench_replay.py --updates 100 --threads 2 --batch-size 1024 --modes uniform pher
    python scripts/bench_replay.py --profile --modes pher --precisions fp32 --batch-size 1024 --threads 2
    python scripts/bench_replay.py --updates 100 --threads 1 --modes pher --precisions fp32 bf16 \
        --update-paths autograd fused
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

from pher_learner_node.agent.native_bf16 import native_bf16
from pher_learner_node.agent.precision import update_precision
from pher_learner_node.config import (
    DDPGConfig,
    LearnerConfig,
    MatmulPrecision,
    NetworkConfig,
    ReplayConfig,
    ReplayMode,
    UpdatePath,
)
from pher_learner_node.episode import Episode, EpisodeDims
from pher_learner_node.learner.core import LearnerCore
from pher_sim_node.envs import make_env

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


PRECISIONS = [p.value for p in MatmulPrecision]
PATHS = [u.value for u in UpdatePath]


def _operands(m: int, k: int, n: int, precision: MatmulPrecision) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    dtype = torch.bfloat16 if precision is MatmulPrecision.BF16 else torch.float32
    return torch.randn(m, k, dtype=dtype), torch.randn(k, n, dtype=dtype), torch.empty(m, n, dtype=dtype)


def gemm_ms(shapes: list[tuple[int, int, int]], precision: MatmulPrecision, repeats: int = 200) -> float:
    """Median time of these products as bare ``torch.mm`` calls in ``precision`` (BF16: bf16 tensors;
    BF32: fp32 tensors under the oneDNN bf16 switch)."""
    operands = [_operands(m, k, n, precision) for m, k, n in shapes]
    times = []
    context = update_precision(MatmulPrecision.BF32 if precision is MatmulPrecision.BF32 else MatmulPrecision.FP32)
    with context:
        for i in range(repeats + 20):
            start = time.perf_counter()
            for a, b, out in operands:
                torch.mm(a, b, out=out)
            if i >= 20:
                times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


def gemm_floor_ms(network: NetworkConfig, batch: int, precision: MatmulPrecision = MatmulPrecision.FP32) -> float:
    """Median time of one update's matrix products as bare ``torch.mm`` calls."""
    return gemm_ms(gemm_shapes(network, batch), precision)


def print_shapes(network: NetworkConfig, batch: int) -> None:
    """GFLOP/s of the update's main products per precision (hidden 1024x256x256, first layers, outputs)."""
    first_actor, first_critic = DIMS.observation + DIMS.goal, DIMS.observation + DIMS.goal + DIMS.action
    shapes = [(batch, network.hidden_size, network.hidden_size), (batch, first_actor, network.hidden_size),
              (batch, first_critic, network.hidden_size), (batch, network.hidden_size, DIMS.action),
              (batch, network.hidden_size, 1)]  # fmt: skip
    print(f"{'GEMM m x k x n':<20}" + "".join(f"{p + ' GFLOP/s':>15}" for p in PRECISIONS))
    # emulated bf16 (no native bf16) takes ~0.1 s per product: a few repeats tell its rate
    repeats = {p: 300 if native_bf16() or p == MatmulPrecision.FP32.value else 5 for p in PRECISIONS}
    for m, k, n in shapes:
        rates = [2 * m * k * n / gemm_ms([(m, k, n)], MatmulPrecision(p), repeats[p]) / 1e6 for p in PRECISIONS]
        print(f"{f'{m} x {k} x {n}':<20}" + "".join(f"{rate:>15.0f}" for rate in rates))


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
        core.agent.observation_normalizer.update(episode.observation)
        core.agent.goal_normalizer.update(desired)


class Case:
    """One (mode, precision, update path) learner over a full buffer, timed in slices of updates."""

    def __init__(
        self,
        mode: ReplayMode,
        precision: MatmulPrecision,
        args: argparse.Namespace,
        compute_reward: object,
        path: UpdatePath = UpdatePath.AUTOGRAD,
    ):
        network = NetworkConfig(hidden_size=args.hidden_size, hidden_layers=args.hidden_layers)
        self.config = LearnerConfig(
            replay=ReplayConfig(mode=mode, capacity_transitions=args.capacity),
            network=network,
            ddpg=DDPGConfig(batch_size=args.batch_size, matmul_precision=precision, update_path=path),
        )
        self.core = LearnerCore(self.config, DIMS, STEPS, compute_reward, seed=0)  # type: ignore[arg-type]
        fill(self.core, np.random.default_rng(0), args.capacity // STEPS)
        self.batch_size = args.batch_size
        self.times: dict[str, list[float]] = {"sample": [], "ddpg": [], "priority": []}
        self.done = 0

    def run(self, updates: int, record: bool = True) -> None:
        replay, agent = self.core.replay, self.core.agent
        for _ in range(updates):
            t0 = time.perf_counter()
            batch = replay.sample(self.batch_size, beta=0.5)
            t1 = time.perf_counter()
            _, td = agent.update(batch)
            t2 = time.perf_counter()
            replay.update_priorities(batch, td)
            t3 = time.perf_counter()
            self.done += 1
            if self.done % self.config.ddpg.target_update_interval == 0:
                agent.update_targets()
            if record:
                self.times["sample"].append(t1 - t0)
                self.times["ddpg"].append(t2 - t1)
                self.times["priority"].append(t3 - t2)


Key = tuple[str, str, str]
"""(replay mode, matmul precision, update path)."""


def bench_all(cases: dict[Key, Case], args: argparse.Namespace) -> dict[Key, dict[str, float]]:
    """Warm every case up, then time ``args.updates`` updates each in ``args.rounds`` interleaved rounds."""
    for case in cases.values():
        case.run(args.warmup, record=False)
    per_round = max(1, args.updates // args.rounds)
    for _ in range(args.rounds):
        for case in cases.values():
            case.run(per_round)
    return {key: summary(case) for key, case in cases.items()}


def summary(case: Case) -> dict[str, float]:
    # medians: robust to the preemption spikes of a shared machine
    sample, ddpg, priority = (1e3 * float(np.median(case.times[k])) for k in ("sample", "ddpg", "priority"))
    total = sample + ddpg + priority
    return {
        "update_ms": total,
        "updates_per_s": 1e3 / total,
        "sample_ms": sample,
        "ddpg_ms": ddpg,
        "priority_ms": priority,
    }


def profile(case: Case, updates: int) -> None:
    """Where one update's time goes (torch.profiler over ``updates`` updates; op self-times per update)."""
    from torch.profiler import ProfilerActivity, record_function
    from torch.profiler import profile as torch_profile

    replay, agent = case.core.replay, case.core.agent
    case.run(20, record=False)
    with torch_profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(updates):
            with record_function("pher::sample_relabel"):
                batch = replay.sample(case.batch_size, beta=0.5)
            with record_function("pher::normalize"):
                agent.network_input(batch.observation, batch.desired_goal)
                agent.network_input(batch.next_observation, batch.desired_goal)
            with record_function("pher::ddpg"):
                _, td = agent.update(batch)
            with record_function("pher::priorities"):
                replay.update_priorities(batch, td)
    gemm = {"aten::mm", "aten::addmm", "aten::bmm", "aten::matmul", "mkldnn::_linear_pointwise"}
    optimizer = {"aten::_fused_adam_", "aten::_foreach_lerp_", "aten::zero_"}
    elementwise = {"aten::clamp_min", "aten::threshold_backward", "aten::relu", "aten::tanh", "aten::tanh_backward",
                   "aten::copy_", "aten::mul", "aten::add", "aten::add_", "aten::sub", "aten::rsub", "aten::pow",
                   "aten::clamp", "aten::sum", "aten::mean", "aten::cat", "aten::neg", "aten::fill_", "aten::square",
                   "aten::div", "aten::mul_", "aten::where", "aten::masked_fill"}  # fmt: skip
    stages: dict[str, float] = {}
    ops = {"GEMMs (mm/addmm)": 0.0, "elementwise (relu, casts, losses)": 0.0, "optimizer (fused Adam)": 0.0}
    for event in prof.key_averages():
        if event.key.startswith("pher::"):
            stages[event.key] = event.cpu_time_total / 1e3 / updates
            continue
        self_ms = event.self_cpu_time_total / 1e3 / updates
        if event.key in gemm:
            ops["GEMMs (mm/addmm)"] += self_ms
        elif event.key in optimizer:
            ops["optimizer (fused Adam)"] += self_ms
        elif event.key in elementwise:
            ops["elementwise (relu, casts, losses)"] += self_ms
    ddpg = stages["pher::ddpg"]
    normalize = stages["pher::normalize"]
    ops["normalizer + batch to tensors"] = normalize
    ops["autograd, dispatch, Python (rest)"] = max(0.0, ddpg - sum(ops.values()))
    total = stages["pher::sample_relabel"] + ddpg + stages["pher::priorities"]
    print(f"profile: {case.config.replay.mode.value}, {case.config.ddpg.matmul_precision.value}, "
          f"{case.config.ddpg.update_path.value}, "
          f"batch {case.batch_size}, {updates} updates, {torch.get_num_threads()} threads "
          f"(torch.profiler; times per update, profiler overhead included)")  # fmt: skip
    print("| part | ms per update | share |\n|---|---|---|")
    rows = {"sampling + relabelling + rewards": stages["pher::sample_relabel"], **ops,
            "priority update": stages["pher::priorities"]}  # fmt: skip
    for name, value in rows.items():
        print(f"| {name} | {value:.2f} | {100 * value / total:.0f} % |")
    print(f"| **total** | **{total:.2f}** | |")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--modes", nargs="+", default=[m.value for m in ReplayMode])
    parser.add_argument(
        "--precisions",
        nargs="+",
        default=PRECISIONS,
        choices=PRECISIONS,
        help="ddpg.matmul_precision values to time side by side (default: all)",
    )
    parser.add_argument("--update-paths", nargs="+", default=[UpdatePath.AUTOGRAD.value], choices=PATHS,
                        help="ddpg.update_path values to time side by side (default: autograd)")  # fmt: skip
    parser.add_argument("--batch-size", type=int, default=1024)
    parser.add_argument("--hidden-size", type=int, default=256)
    parser.add_argument("--hidden-layers", type=int, default=3)
    parser.add_argument("--capacity", type=int, default=1_000_000)
    parser.add_argument("--updates", type=int, default=200)
    parser.add_argument("--rounds", type=int, default=5, help="interleaved timing rounds per case")
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--peak-gflops", type=float, default=330.0)
    parser.add_argument("--shapes", action="store_true", help="also print GFLOP/s of the main shapes per precision")
    parser.add_argument("--profile", action="store_true", help="profile the first mode x precision and exit")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    compute_reward = make_env("FetchPush-v4").unwrapped.compute_reward  # type: ignore[attr-defined]
    network = NetworkConfig(hidden_size=args.hidden_size, hidden_layers=args.hidden_layers)
    if args.profile:
        first = Case(ReplayMode(args.modes[0]), MatmulPrecision(args.precisions[0]), args, compute_reward,
                     UpdatePath(args.update_paths[0]))  # fmt: skip
        profile(first, args.updates)
        return 0
    floor = flop_floor_ms(network, args.batch_size, args.peak_gflops)
    flops = sum(2 * m * k * n for m, k, n in gemm_shapes(network, args.batch_size))
    native = native_bf16()
    measured = [p for p in PRECISIONS if native or p == MatmulPrecision.FP32.value]
    gemm = {p: gemm_floor_ms(network, args.batch_size, MatmulPrecision(p)) for p in measured}
    best = gemm["bf16"] if native else gemm["fp32"]
    print(f"batch {args.batch_size}, {args.hidden_layers}x{args.hidden_size}, buffer {args.capacity:.0e}, "
          f"{args.threads} torch threads; FLOP floor {floor:.2f} ms/update at {args.peak_gflops:.0f} GFLOP/s; "
          f"{flops / 1e9:.2f} GFLOP of products per update")  # fmt: skip
    for p, ms in gemm.items():
        print(f"  GEMM floor {p:<5} {ms:6.2f} ms ({flops / ms / 1e6:4.0f} GFLOP/s)")
    if not native:
        print("  no native bf16 on this CPU: bf32 and bf16 floors not measured (bf32 is fp32, bf16 emulated); "
              "x gemm and x fp32 are against the fp32 floor")  # fmt: skip
    if args.shapes:
        print_shapes(network, args.batch_size)
    cases = {(m, p, u): Case(ReplayMode(m), MatmulPrecision(p), args, compute_reward, UpdatePath(u))
             for m in args.modes for p in args.precisions for u in args.update_paths}  # fmt: skip
    results = bench_all(cases, args)
    header = (
        f"{'mode':<14}{'precision':>10}{'path':>9}{'updates/s':>10}{'update ms':>11}{'x floor':>9}{'x gemm':>8}{'x amx' if native else 'x fp32':>7}"
        f"{'sample ms':>11}{'ddpg ms':>9}{'prio ms':>9}{'sample %':>10}{'prio %':>8}"
    )
    print(header)
    for (name, precision, path), r in results.items():
        print(
            f"{name:<14}{precision:>10}{path:>9}{r['updates_per_s']:>10.1f}{r['update_ms']:>11.2f}{r['update_ms'] / floor:>9.2f}"
            f"{r['update_ms'] / gemm.get(precision, gemm['fp32']):>8.2f}{r['update_ms'] / best:>7.2f}"
            f"{r['sample_ms']:>11.2f}{r['ddpg_ms']:>9.2f}{r['priority_ms']:>9.3f}"
            f"{100 * r['sample_ms'] / r['update_ms']:>9.1f}%{100 * r['priority_ms'] / r['update_ms']:>7.1f}%"
        )
    for precision, path in itertools.product(args.precisions, args.update_paths):
        for name in ("pher", "pher_weighted"):
            if (name, precision, path) in results and ("uniform", precision, path) in results:
                r, u = results[name, precision, path], results["uniform", precision, path]
                extra = r["sample_ms"] + r["priority_ms"] - u["sample_ms"]
                print(
                    f"{name} ({precision}, {path}): prioritized sampling + priority updates cost {extra:.2f} "
                    f"ms/update beyond uniform sampling = {100 * extra / r['update_ms']:.1f}% of its update"
                )
    old = ("fp32", UpdatePath.AUTOGRAD.value)
    for name, precision, path in results:
        if (precision, path) != old and (name, *old) in results:
            ratio = results[(name, *old)]["update_ms"] / results[name, precision, path]["update_ms"]
            print(f"{name}: {precision} {path} update {ratio:.2f}x faster than fp32 autograd (same run)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
