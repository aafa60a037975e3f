#!/usr/bin/env python3
"""Env steps/s through the ROS lockstep vs a raw gymnasium loop on the same env (a benchmark, not a test).

For each env id it starts a real ``pher_sim_node`` process (lockstep), then alternates, ``--rounds`` times:

- raw:       ``gym.make(env_id)``; ``step`` with precomputed random actions (reset at episode end);
- lean:      an in-process client that answers each step record with the next precomputed action, using the
             contract codecs (``StepRecord.from_msg``, ``to_msg(JointCommand)``) and a direct subscription read;
- gym:       the same through :class:`pher_sim_node.gym_client.RosGoalEnv` (what a gymnasium learner sees).

It prints the median steps/s of each and the ratios to raw. Timings are wall-clock on a shared machine.

It also measures the floor that any lockstep over DDS has here: the median round trip of a step-record-sized
raw message between this process and an echo process (the same direct reads, no env, no codec). One env step
costs at least one raw step plus that round trip, so ``raw_ms / (raw_ms + rtt_ms)`` is the best ratio possible.

``--wakeup`` measures only that round trip, with the echo busy for 0 or 1 ms before it replies (as a sim is
while MuJoCo steps), and with this side blocking at once or polling for a while first. It tells how much of
the lockstep's loss is the waiting side's wake-up after a ~1 ms block.

    python scripts/bench_sim.py [--env-ids FetchPush-v4 HandManipulateBlock-v1] [--steps 2000] [--rounds 3] [--cpu 1]
    python scripts/bench_sim.py --wakeup
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _isolate() -> None:
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if "ROS_DOMAIN_ID" not in os.environ:
        from tests.harness.domain import reserve_domain_id

        os.environ["ROS_DOMAIN_ID"] = str(reserve_domain_id())
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)


PING_TOPIC = "/pher_bench/ping"
PONG_TOPIC = "/pher_bench/pong"
STEP_SIZED_PAYLOAD = b"\x00\x01\x00\x00" + bytes(600)
"""A CDR header and about a FetchPush step record's bytes (``--wakeup`` sends it; so do the tests)."""


def _direct_pair(node, inbound: str, outbound: str):  # type: ignore[no-untyped-def]
    from std_msgs.msg import Float64MultiArray

    from pher_msgs_py import qos_profiles
    from pher_sim_node.direct import DirectReader

    reader = DirectReader(node, Float64MultiArray, inbound, qos_profiles.STEP_QOS, raw=True)
    publisher = node.create_publisher(Float64MultiArray, outbound, qos_profiles.STEP_QOS)
    while publisher.get_subscription_count() == 0 or reader.subscription.get_publisher_count() == 0:
        time.sleep(0.01)
    return reader, publisher


def _receive(reader, deadline: float, spin_s: float = 0.0) -> bytes:  # type: ignore[no-untyped-def]
    """The next message; polls ``take`` for ``spin_s`` before it blocks in the wait set."""
    spin_until = time.perf_counter() + spin_s
    while (message := reader.take()) is None:
        if time.perf_counter() < spin_until:
            continue
        if time.monotonic() > deadline:
            raise TimeoutError("no reply from the echo process")
        reader.wait(0.5)
    return message  # type: ignore[no-any-return]


def echo_main(idle_s: int, work_ms: float) -> int:
    """The echo side of the round-trip measurement: send every raw message back, after ``work_ms`` of
    busy work, until none came for ``idle_s`` seconds (or SIGTERM)."""
    import rclpy
    from rclpy.node import Node

    rclpy.init()
    # SIGTERM ends the loop below (rclpy's own handler only shuts the context down, and the loop went on until
    # ``idle_s`` without pings: the measuring side waited 10 s for it, then killed it)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    node = Node("bench_echo")
    reader, publisher = _direct_pair(node, PING_TOPIC, PONG_TOPIC)
    try:
        while True:
            message = _receive(reader, time.monotonic() + idle_s)
            busy_until = time.perf_counter() + work_ms / 1000.0
            while time.perf_counter() < busy_until:
                pass
            publisher.publish(message)
    except (TimeoutError, KeyboardInterrupt):
        pass
    finally:
        node.destroy_node()
        from rclpy.utilities import try_shutdown

        try_shutdown()
    return 0


def round_trip_s(  # type: ignore[no-untyped-def]
    context, payload: bytes, count: int = 2000, work_ms: float = 0.0, spin_s: float = 0.0
) -> float:
    """Median round trip of ``payload`` (serialized bytes) to an echo process and back; the echo works
    ``work_ms`` before each reply, and this side polls ``spin_s`` before blocking.

    Matched endpoint counts on one side do not mean the other side has matched too, so the first
    pings may be lost: it pings every 0.1 s until a reply comes back, drains the extra replies, and
    only then times ``count`` round trips."""
    from rclpy.node import Node

    echo = subprocess.Popen([sys.executable, __file__, "--echo", "30", "--echo-work-ms", str(work_ms)])
    node = Node("bench_ping", context=context)
    try:
        reader, publisher = _direct_pair(node, PONG_TOPIC, PING_TOPIC)
        deadline = time.monotonic() + 30.0
        while reader.take() is None:
            if time.monotonic() > deadline or echo.poll() is not None:
                raise TimeoutError("no reply from the echo process")
            publisher.publish(payload)
            reader.wait(0.1)
        drain_until = time.monotonic() + 0.5
        while time.monotonic() < drain_until:
            reader.take()
            reader.wait(0.05)
        times = []
        for _ in range(count):
            start = time.perf_counter()
            publisher.publish(payload)
            _receive(reader, time.monotonic() + 10.0, spin_s)
            times.append(time.perf_counter() - start)
        return statistics.median(times[count // 10 :])
    finally:
        node.destroy_node()
        echo.terminate()
        try:
            echo.wait(timeout=10)
        except subprocess.TimeoutExpired:
            echo.kill()
            echo.wait()


def raw_loop(env_id: str, actions: list[Any], seed: int) -> float:
    import gymnasium as gym

    env = gym.make(env_id)
    env.reset(seed=seed)
    start = time.perf_counter()
    for action in actions:
        _obs, _reward, terminated, truncated, _info = env.step(action)
        if terminated or truncated:
            env.reset()
    elapsed = time.perf_counter() - start
    env.close()
    return len(actions) / elapsed


def lean_loop(context: Any, sim_id: str, sizes: Any, actions: list[Any], timeout_s: float = 10.0) -> float:
    """Answer every record of a fresh episode (and the ones after it) with the next action; returns steps/s."""
    from rclpy.node import Node
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import Trigger

    from pher_msgs_py import SegmentSizes, StepRecord, qos_profiles, topics
    from pher_msgs_py.fast_codec import RawCommandCodec, RawStepCodec
    from pher_sim_node.direct import DirectReader

    decoder = RawStepCodec(SegmentSizes(*sizes))
    encoder = RawCommandCodec(sizes[2])
    node = Node("bench_lean_client", context=context)
    try:
        reader = DirectReader(node, Float64MultiArray, topics.step_topic(sim_id), qos_profiles.STEP_QOS, raw=True)
        publisher = node.create_publisher(Float64MultiArray, topics.command_topic(sim_id), qos_profiles.COMMAND_QOS)
        reset = node.create_client(Trigger, topics.reset_service(sim_id))
        while publisher.get_subscription_count() == 0 or reader.subscription.get_publisher_count() == 0:
            time.sleep(0.01)
        from rclpy.executors import SingleThreadedExecutor

        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        reset.wait_for_service(timeout_sec=timeout_s)
        future = reset.call_async(Trigger.Request())
        executor.spin_until_future_complete(future, timeout_sec=timeout_s)
        executor.remove_node(node)
        executor.shutdown(timeout_sec=1.0)
        answered = (int(future.result().message.split()[1]), -1)
        steps = 0
        start = 0.0
        deadline = time.monotonic() + timeout_s
        while steps < len(actions):
            message = reader.take()
            if message is None:
                if time.monotonic() > deadline:
                    raise TimeoutError(f"no step record after {steps} steps")
                reader.wait(0.5)
                continue
            record = decoder.decode(message) or StepRecord.from_msg(deserialize_message(message, Float64MultiArray))
            if record.done or (record.episode, record.step) <= answered:
                continue  # closing records (the next episode follows at once), republished or old records
            publisher.publish(encoder.encode(record.episode, record.step, actions[steps]))
            if steps == 0:
                start = time.perf_counter()
            steps += 1
            answered = (record.episode, record.step)
            deadline = time.monotonic() + timeout_s
        return (steps - 1) / (time.perf_counter() - start)
    finally:
        node.destroy_node()


def gym_loop(context: Any, sim_id: str, actions: list[Any], seed: int) -> float:
    from pher_sim_node.gym_client import RosGoalEnv

    env = RosGoalEnv(sim_id, context=context)
    try:
        env.reset(seed=seed)
        start = time.perf_counter()
        for action in actions:
            _obs, _reward, terminated, truncated, _info = env.step(action)
            if terminated or truncated:
                env.reset()
        return len(actions) / (time.perf_counter() - start)
    finally:
        env.close()


def bench(env_id: str, steps: int, rounds: int, seed: int) -> dict[str, float]:
    import numpy as np
    import rclpy
    from rclpy.context import Context

    from pher_sim_node.envs import default_sim_id, make_env, segment_sizes

    probe = make_env(env_id)
    segments = segment_sizes(probe)
    probe.close()
    action_size = segments.action
    sizes = (segments.observation, segments.goal, action_size)
    rng = np.random.default_rng(seed)
    actions = list(rng.uniform(-1.0, 1.0, (steps, action_size)))
    sim_id = default_sim_id(env_id)
    node_process = subprocess.Popen(
        [sys.executable, "-m", "pher_sim_node", "--ros-args", "-p", f"env_id:={env_id}", "-p", f"seed:={seed}"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    context = Context()
    rclpy.init(context=context)
    results: dict[str, list[float]] = {"raw": [], "lean": [], "gym": [], "rtt": []}
    try:
        # measure nothing while the node process is still importing and building its env
        from rclpy.node import Node
        from std_msgs.msg import String

        from pher_msgs_py import qos_profiles, topics

        probe_node = Node("bench_probe", context=context)
        probe_node.create_subscription(String, topics.spec_topic(sim_id), lambda _m: None, qos_profiles.LATCHED_QOS)
        deadline = time.monotonic() + 60
        while probe_node.count_publishers(topics.spec_topic(sim_id)) == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        probe_node.destroy_node()
        time.sleep(1.0)
        for _ in range(rounds):
            results["raw"].append(raw_loop(env_id, actions, seed))
            results["lean"].append(lean_loop(context, sim_id, sizes, actions))
            results["gym"].append(gym_loop(context, sim_id, actions, seed))
        from pher_msgs_py import SegmentSizes, StepRecord
        from pher_msgs_py.fast_codec import RawStepCodec

        record = StepRecord(
            episode=0, step=1, observation=np.zeros(sizes[0]), achieved_goal=np.zeros(sizes[1]),
            desired_goal=np.zeros(sizes[1]), action=np.zeros(sizes[2]), reward=-1.0,
            terminated=False, truncated=False, is_success=False,
        )  # fmt: skip
        results["rtt"].append(round_trip_s(context, RawStepCodec(SegmentSizes(*sizes)).encode(record)))
    finally:
        context.try_shutdown()
        node_process.send_signal(2)
        try:
            node_process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            node_process.kill()
    return {name: statistics.median(values) for name, values in results.items()}


def wakeup_table() -> int:
    """Round trip with the echo busy 0 or 1 ms before replying, blocking at once or polling first."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    print(f"{'echo work ms':>13}{'spin ms':>9}{'RTT us':>9}{'RTT - work us':>15}")
    try:
        for work_ms in (0.0, 1.0):
            for spin_s in (0.0, 0.0003, 0.0015):
                rtt = round_trip_s(context, STEP_SIZED_PAYLOAD, count=1500, work_ms=work_ms, spin_s=spin_s)
                print(
                    f"{work_ms:>13.1f}{spin_s * 1e3:>9.1f}{rtt * 1e6:>9.0f}{rtt * 1e6 - work_ms * 1e3:>15.0f}",
                    flush=True,
                )
    finally:
        context.try_shutdown()
    print("RTT - work: what the round trip costs beyond the echo's work; spin: this side polls before it blocks")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env-ids", nargs="+", default=["FetchPush-v4", "HandManipulateBlock-v1"])
    parser.add_argument("--steps", type=int, default=2000, help="env steps per measurement")
    parser.add_argument("--rounds", type=int, default=3, help="alternating measurements per loop (median)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--wakeup", action="store_true", help="only the round trip: echo work 0/1 ms x spin 0/0.3/1.5 ms"
    )
    parser.add_argument("--echo", type=int, default=0, help=argparse.SUPPRESS)  # internal: the echo process (idle s)
    parser.add_argument("--echo-work-ms", type=float, default=0.0, help=argparse.SUPPRESS)  # internal: its busy work
    parser.add_argument(
        "--cpu",
        type=int,
        default=None,
        help="pin this process and the node to one CPU: the ROS path then gets no second core (conservative; "
        "on a machine shared with other load it also stops two processes from drawing two shares of CPU)",
    )
    args = parser.parse_args()
    if args.echo:
        return echo_main(args.echo, args.echo_work_ms)
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})  # inherited by the node process
    _isolate()
    if args.wakeup:
        return wakeup_table()
    print(
        f"{'env id':<26}{'raw steps/s':>12}{'lean ROS':>10}{'ratio':>7}{'RosGoalEnv':>12}{'ratio':>7}"
        f"{'DDS RTT us':>12}{'best ratio':>12}"
    )
    for env_id in args.env_ids:
        result = bench(env_id, args.steps, args.rounds, args.seed)
        raw, rtt = result["raw"], result["rtt"]
        best = (1.0 / raw) / (1.0 / raw + rtt)
        print(
            f"{env_id:<26}{raw:>12.0f}{result['lean']:>10.0f}{result['lean'] / raw:>7.2f}"
            f"{result['gym']:>12.0f}{result['gym'] / raw:>7.2f}{rtt * 1e6:>12.0f}{best:>12.2f}",
            flush=True,
        )
    print("best ratio = raw step / (raw step + DDS round trip): the ceiling of any lockstep over DDS here")
    return 0


if __name__ == "__main__":
    sys.exit(main())
