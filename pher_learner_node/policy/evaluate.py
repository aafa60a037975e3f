"""``python scripts/evaluate.py POLICY --env E --episodes N``: evaluate a policy file over ROS, no learner.

    python scripts/evaluate.py policy.onnx --episodes 20 --seed 0 --out runs/eval_reach
    python scripts/evaluate.py runs/x/checkpoint.pt --episodes 20 --record runs/eval_bag --render eval.gif

POLICY is an ONNX file written by ``pher-export`` (with its ``.json`` sidecar) or a training
checkpoint. ``--env`` defaults to the policy's env id and must match it; ``--env-module`` defaults to
the module the policy was trained with (recorded in the sidecar or the checkpoint's config), and one that
differs from it is refused. The run_stack supervisor
starts ``--num-sims`` sims (``<base>_eval<i>``, seeds ``S·1000 + i``) and the standalone policy node
(``policy_file:=POLICY``, every episode deterministic), plus the recorder with ``--record``. The policy
node starts only once every sim's step stream reaches this process (and the recorder), so no episode
start is missed: the lockstep sims wait at step 0 until then. This process counts the first complete
episodes of each sim (N split over the sims, :mod:`pher_learner_node.policy.evaluation`), so the same seeds
count the same episodes, then stops every child.

Prints the success rate with its 95 % Wilson interval, the mean return and episode length, and writes
``OUT/eval.json`` (``success_rate``, ``success_rate_95``, ``episodes``, ``env_id``, ``policy_sha256``,
every episode, …) and ``OUT/logs/``. ``--render out.gif`` also renders ``--render-episodes``
episodes of the same policy in-process, offscreen (``MUJOCO_GL``, default egl).
Exit codes: 0 done, 1 a child failed, 2 bad input (one line, nothing started).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import time
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

from pher_learner_node.front_door import (
    FrontDoorError,
    add_env_arguments,
    check_env_id,
    check_input_file,
    check_new_or_empty_dir,
    check_output_dir,
    check_output_file,
)
from pher_learner_node.policy.evaluation import EpisodeTally, split_quota
from pher_learner_node.policy.file import LoadedPolicy, PolicyFileError, load_policy_file
from pher_learner_node.stack.supervisor import ChildRole, ChildSpec, EventKind, Supervisor
from pher_msgs_py.exit_codes import ExitCode
from pher_msgs_py.ros_env import Discovery, child_environment
from pher_sim_node.envs import EnvRef, UnsupportedEnvError

EVAL_NAME = "eval.json"
MONITOR_DEPTH = 2000
"""Step records the monitor's reader may hold (the sims' writers keep 100)."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="evaluate.py", description=__doc__, allow_abbrev=False,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    parser.add_argument("policy", type=Path, help="policy.onnx (pher-export) or a checkpoint.pt")
    add_env_arguments(parser, required=False, env_help="env id (default: the policy's; must match it)")
    parser.add_argument("--episodes", type=int, default=10, help="episodes to count (default 10)")
    parser.add_argument("--seed", type=int, default=0, help="sim i is seeded S*1000 + i (default 0)")
    parser.add_argument("--num-sims", type=int, default=1, help="sims run in parallel (default 1)")
    parser.add_argument(
        "--out", type=Path, default=None, help="folder for eval.json and logs/ (default runs/eval_<time>)"
    )
    parser.add_argument("--record", type=Path, default=None, metavar="DIR", help="also record a rosbag2 bag into DIR")
    parser.add_argument("--render", type=Path, default=None, metavar="OUT.gif", help="also render episodes offscreen")
    parser.add_argument("--render-episodes", type=int, default=2, help="episodes rendered with --render (default 2)")
    parser.add_argument("--discovery", choices=["localhost", "subnet"], default="localhost",
                        help="DDS discovery range of every node (default localhost)")  # fmt: skip
    parser.add_argument("--timeout-s", type=float, default=600.0, help="give up after this long (default 600)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def env_of(args: argparse.Namespace, policy: LoadedPolicy) -> EnvRef:
    """The env to evaluate on: ``--env`` (default: the policy's id) with ``--env-module`` (or ``--env``'s
    ``MODULE:``), the policy's recorded module where neither names one; FrontDoorError if a module named here
    differs from the recorded one, or the id from the policy's."""
    try:
        ref = EnvRef.parse(args.env or policy.info.env_id, args.env_module)
    except UnsupportedEnvError as error:
        raise FrontDoorError(f"--env: {error}") from None
    recorded = policy.info.env_module
    if ref.module and recorded and ref.module != recorded:
        raise FrontDoorError(f"--env-module {ref.module}: the policy's env {policy.info.env_id} was trained with "
                             f"env module {recorded}")  # fmt: skip
    ref = EnvRef(ref.env_id, ref.module or recorded)
    check_env_id(str(ref))
    if ref.env_id != policy.info.env_id:
        raise FrontDoorError(f"--env {ref.env_id}: the policy was trained on {policy.info.env_id}")
    return ref


def check_arguments(args: argparse.Namespace) -> tuple[LoadedPolicy, EnvRef, Path]:
    """Every up-front check; FrontDoorError / PolicyFileError with one line."""
    check_input_file(args.policy, "POLICY")
    policy = load_policy_file(args.policy)
    ref = env_of(args, policy)
    env_id = ref.env_id
    for name in ("episodes", "num_sims", "render_episodes"):
        if getattr(args, name) < 1:
            raise FrontDoorError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.seed < 0:
        raise FrontDoorError(f"--seed must be >= 0, got {args.seed}")
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    out = check_output_dir(args.out or Path("runs") / f"eval_{stamp}_{env_id}")
    if args.record is not None:
        check_new_or_empty_dir(args.record, "--record")
    if args.render is not None:
        check_output_file(args.render, "--render")
        if args.render.suffix.lower() not in (".gif", ".mp4"):
            raise FrontDoorError(f"--render {args.render}: must end in .gif or .mp4")
    return policy, ref, out


def child_specs(policy: Path, env_id: str, sim_ids: list[str], seed: int, record: Path | None,
                env_module: str = "") -> list[ChildSpec]:  # fmt: skip
    def sim_argv(sim_id: str, sim_seed: int, respawns: int) -> list[str]:
        return [sys.executable, "-m", "pher_sim_node", "--ros-args", "-r", f"__node:=sim_{sim_id}",
                "-p", f"env_id:={env_id}", "-p", f"sim_id:={sim_id}", "-p", f"seed:={sim_seed}",
                *(["-p", f"env_module:={env_module}"] if env_module else [])]  # fmt: skip

    ids = "[" + ", ".join(sim_ids) + "]"
    specs = [
        ChildSpec("policy", ChildRole.POLICY,
                  lambda r: [sys.executable, "-m", "pher_learner_node.policy.node", "--ros-args",
                             "-p", f"policy_file:={policy.resolve()}", "-p", f"sim_ids:={ids}"]),
    ]  # fmt: skip
    for i, sim_id in enumerate(sim_ids):
        specs.append(ChildSpec(sim_id, ChildRole.EVAL_SIM, functools.partial(sim_argv, sim_id, seed * 1000 + i)))
    if record is not None:
        specs.append(ChildSpec("recorder", ChildRole.RECORDER,
                               lambda r: [sys.executable, "-m", "pher_msgs_py.tools.record", str(record)],
                               stop_timeout_s=30.0))  # fmt: skip
    return specs


def watch(supervisor: Supervisor, tally: EpisodeTally, discovery: Discovery, timeout_s: float,
          show_progress: bool) -> tuple[str, dict[str, Any]]:  # fmt: skip
    """Start the children, count episodes until the tally is complete; returns (reason, failure)."""
    from pher_learner_node.stack.monitor import supervisor_client

    with supervisor_client("pher_evaluate", discovery) as (node, executor, received):
        return _watch(supervisor, tally, timeout_s, show_progress, node, executor, received)


def _watch(supervisor: Supervisor, tally: EpisodeTally, timeout_s: float, show_progress: bool, node: Any,
           executor: Any, received: list[int]) -> tuple[str, dict[str, Any]]:  # fmt: skip
    from rclpy.qos import QoSProfile
    from std_msgs.msg import Float64MultiArray
    from tqdm import tqdm

    from pher_msgs_py import ContractError, StepRecord
    from pher_msgs_py.qos_profiles import STEP_QOS
    from pher_msgs_py.topics import step_topic

    total = sum(tally.quota.values())
    bar = tqdm(total=total, desc="evaluate", unit="episode", disable=not show_progress)

    def on_step(sim_id: str, message: Float64MultiArray) -> None:
        try:
            record = StepRecord.from_msg(message)
        except ContractError:
            return
        done = record.terminated or record.truncated
        if tally.add(sim_id, record.episode, record.step, record.reward, done, record.is_success) is not None:
            bar.update(1)

    # A deep reader queue: a monitor slowed by a loaded machine must not lose records of counted episodes.
    qos = QoSProfile(history=STEP_QOS.history, depth=MONITOR_DEPTH, reliability=STEP_QOS.reliability,
                     durability=STEP_QOS.durability)  # fmt: skip
    subscriptions = {
        sim_id: node.create_subscription(Float64MultiArray, step_topic(sim_id), functools.partial(on_step, sim_id), qos)
        for sim_id in tally.quota
    }
    readers = 2 if "recorder" in supervisor.children else 1
    reason, failure = "finished", {}
    deadline = time.monotonic() + timeout_s

    def matched() -> bool:
        """Every sim's step stream reaches this monitor (and the recorder): only then may the policy act."""
        return all(
            subscriptions[sim_id].get_publisher_count() >= 1 and node.count_subscribers(step_topic(sim_id)) >= readers
            for sim_id in tally.quota
        )

    try:
        supervisor.start([name for name in supervisor.children if name != "policy"])
        policy_started = False
        while not tally.complete:
            if not policy_started and matched():
                supervisor.start(["policy"])  # the sims wait at step 0 (lockstep) until the policy answers
                policy_started = True
            executor.spin_once(timeout_sec=0.1)
            if received:
                reason = "interrupted"
                break
            if time.monotonic() > deadline:
                reason = "timed out"
                break
            for event in supervisor.poll():
                if event.kind is EventKind.FAILED:
                    failure = {"child": event.name, "exit_code": event.exit_code, "error": event.error_line}
            if failure:
                reason = "failed"
                break
    finally:
        bar.close()
        supervisor.stop()
    return reason, failure


def render(policy: LoadedPolicy, env_id: str, out: Path, episodes: int, seed: int) -> str:
    """Offscreen frames of ``episodes`` deterministic episodes (env seeds ``seed + i``) → GIF/MP4."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    if os.environ["MUJOCO_GL"] in ("egl", "osmesa"):
        os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
    from pher_learner_node.experiments.render import render_episodes, write_animation

    results = render_episodes(policy, env_id, episodes, seed)
    write_animation([frame for result in results for frame in result.frames], out, fps=25.0)
    return f"rendered {episodes} episode(s) to {out} (success {sum(r.success for r in results)}/{episodes})"


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        policy, ref, out = check_arguments(args)
    except (FrontDoorError, PolicyFileError) as error:
        print(f"evaluate.py: error: {error}", file=sys.stderr)
        return ExitCode.CONFIG_ERROR
    env_id = ref.env_id
    from pher_learner_node.stack.roles import sim_base_name

    sim_ids = [f"{sim_base_name(env_id)}_eval{i}" for i in range(args.num_sims)]
    tally = EpisodeTally(split_quota(args.episodes, sim_ids))
    discovery = Discovery.SUBNET if args.discovery == "subnet" else Discovery.LOCALHOST
    env = child_environment(discovery)
    env.setdefault("PYTHONUNBUFFERED", "1")
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = root + (":" + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    specs = child_specs(args.policy, env_id, sim_ids, args.seed, args.record, ref.module)
    supervisor = Supervisor(specs, out / "logs", env, max_respawns=0, status_path=out / "supervisor.json")
    print(f"evaluate.py: {policy.kind} policy {args.policy} on {ref}, {args.episodes} episode(s) over "
          f"{len(sim_ids)} sim(s), seed {args.seed}; output in {out}", file=sys.stderr)  # fmt: skip
    start = time.monotonic()
    reason, failure = watch(supervisor, tally, discovery, args.timeout_s, not args.no_progress)
    summary = tally.summary()
    document = {
        **summary, "env_id": env_id, "env_module": ref.module, "policy": str(args.policy.resolve()),
        "policy_kind": policy.kind, "policy_sha256": policy.sha256, "policy_source": dict(policy.info.source),
        "seed": args.seed, "sim_ids": sim_ids, "requested_episodes": args.episodes, "reason": reason,
        "wall_s": round(time.monotonic() - start, 3), **({"failed": failure} if failure else {}),
    }  # fmt: skip
    (out / EVAL_NAME).write_text(json.dumps(document, indent=2, default=str, allow_nan=True) + "\n")
    if reason != "finished":
        detail = f" ({failure['child']} exited {failure['exit_code']}: {failure['error']})" if failure else ""
        print(f"evaluate.py: {reason}{detail} after {summary['episodes']} episode(s); see {out}", file=sys.stderr)
        return ExitCode.CONFIG_ERROR if failure.get("exit_code") == ExitCode.CONFIG_ERROR else 1
    low, high = summary["success_rate_95"]
    print(f"success rate {summary['success_rate']:.3f} (95 % interval {low:.3f}-{high:.3f}) over "
          f"{summary['episodes']} episodes, mean return {summary['mean_return']:.2f}, mean episode length "
          f"{summary['mean_episode_length']:.1f}; wrote {out / EVAL_NAME}")  # fmt: skip
    if args.render is not None:
        print(render(policy, str(ref), args.render, args.render_episodes, args.seed * 1000), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
