"""Real pher_sim_node processes over real DDS (loopback, private domain): determinism, bad commands, timeouts,
life cycle, and the derived topics. The client is RosGoalEnv or a raw rclpy node."""

from __future__ import annotations

import itertools
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String
from std_srvs.srv import Trigger

from pher_msgs_py import EnvSpec, JointCommand, StepRecord, qos_profiles, topics
from pher_msgs_py.ros_messages import to_msg
from pher_sim_node import envs  # noqa: F401 - registers the gymnasium-robotics envs for the local replays
from pher_sim_node.gym_client import RosGoalEnv
from tests.harness.processes import NodeProcess, spin_until, wait_for_publishers

CONFIG = Path(__file__).resolve().parents[2] / "config" / "sim.yaml"
pytestmark = [pytest.mark.dds, pytest.mark.timeout(90)]


@pytest.fixture
def until(ros_node: Any) -> Callable[[Callable[[], object], float], bool]:
    """``until(predicate, timeout)``: spin the test node until the predicate holds."""

    def _until(predicate: Callable[[], object], timeout: float) -> bool:
        return spin_until(ros_node, lambda: bool(predicate()), timeout)

    return _until


def start_sim(spawn: Callable[..., NodeProcess], env_id: str, name: str, **parameters: object) -> NodeProcess:
    args = [sys.executable, "-m", "pher_sim_node", "--ros-args", "-p", f"env_id:={env_id}"]
    for key, value in parameters.items():
        args += ["-p", f"{key}:={str(value).lower() if isinstance(value, bool) else value}"]
    return spawn(args, name)


def sent_action(rng: np.random.Generator, size: int) -> np.ndarray:
    return rng.uniform(-1.0, 1.0, size)


def assert_same(observation: dict[str, np.ndarray], expected: dict[str, np.ndarray], where: str) -> None:
    for key in ("observation", "achieved_goal", "desired_goal"):
        assert observation[key].tobytes() == expected[key].tobytes(), f"{where}: {key} differs"


@pytest.mark.parametrize(("env_id", "episodes"), [("FetchPush-v4", 3), ("HandManipulateBlock-v1", 2)])
def test_stream_is_bit_identical_to_a_local_replay(
    spawn: Callable[..., NodeProcess], ros_node: Any, env_id: str, episodes: int
) -> None:
    seed = 42
    sim_id = f"det_{episodes}"
    process = start_sim(spawn, env_id, "sim", sim_id=sim_id, seed=seed)
    wait_for_publishers(ros_node, [topics.spec_topic(sim_id)], 30.0, [process])
    remote = RosGoalEnv(sim_id, context=ros_node.context)
    local = gym.make(env_id)
    assert remote.observation_space == local.observation_space
    assert remote.action_space == local.action_space
    rng = np.random.default_rng(7)
    steps = 0
    for episode in range(episodes):
        observation, _ = remote.reset()
        expected, _ = local.reset(seed=seed if episode == 0 else None)
        assert remote.last_record is not None and remote.last_record.episode == episode
        assert_same(observation, expected, f"episode {episode} reset")
        while True:
            action = sent_action(rng, remote.sim_spec.action_size)
            observation, reward, terminated, truncated, info = remote.step(action)
            expected, expected_reward, expected_terminated, expected_truncated, expected_info = local.step(action)
            steps += 1
            where = f"episode {episode} step {remote.last_record.step}"
            assert_same(observation, expected, where)
            assert np.float64(reward).tobytes() == np.float64(expected_reward).tobytes(), where
            assert (terminated, truncated) == (expected_terminated, expected_truncated), where
            assert info["is_success"] == float(expected_info["is_success"]), where
            assert remote.last_record.action.tobytes() == action.tobytes(), "the record holds the applied action"
            if terminated or truncated:
                break
    assert steps == episodes * local.spec.max_episode_steps
    remote.close()


def test_gymnasium_env_checker_passes_over_ros(spawn: Callable[..., NodeProcess], ros_node: Any) -> None:
    from gymnasium.utils.env_checker import check_env

    process = start_sim(spawn, "FetchReach-v4", "sim", sim_id="checked")
    wait_for_publishers(ros_node, [topics.spec_topic("checked")], 30.0, [process])
    remote = RosGoalEnv("checked", context=ros_node.context)
    check_env(remote, skip_render_check=True)
    # a seeded reset re-seeds the remote env: same as a local seeded reset
    observation, _ = remote.reset(seed=5)
    expected, _ = gym.make("FetchReach-v4").reset(seed=5)
    assert_same(observation, expected, "reset(seed=5)")
    remote.close()


def raw_command(
    episode: float, step: float, action: list[float], labels: tuple[str, ...] = ("episode", "step", "action")
) -> Float64MultiArray:
    message = Float64MultiArray()
    sizes = [1, 1, len(action)][: len(labels)]
    message.layout.dim = [
        MultiArrayDimension(label=label, size=size, stride=sum(sizes[:i]))
        for i, (label, size) in enumerate(zip(labels, sizes, strict=True))
    ]
    message.data = [float(episode), float(step), *action][: sum(sizes)]
    return message


class Listener:
    """Collects step records and the latest diagnostics of one sim on the test's node."""

    def __init__(self, node: Any, sim_id: str) -> None:
        self.records: list[StepRecord] = []
        self.diagnostics: dict[str, str] = {}
        self.sim_id = sim_id
        node.create_subscription(Float64MultiArray, topics.step_topic(sim_id), self._on_step, qos_profiles.STEP_QOS)
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS_TOPIC, self._on_diagnostics, 10)

    def _on_step(self, message: Float64MultiArray) -> None:
        self.records.append(StepRecord.from_msg(message))

    def _on_diagnostics(self, message: DiagnosticArray) -> None:
        for status in message.status:
            if status.hardware_id == self.sim_id:
                self.diagnostics = {value.key: value.value for value in status.values}

    def count(self, key: str) -> int:
        return int(self.diagnostics.get(key, "-1"))


def test_bad_commands_are_never_applied_and_counted_on_diagnostics(
    spawn: Callable[..., NodeProcess], ros_node: Any, until: Any
) -> None:
    sim_id = "bad_commands"
    process = start_sim(spawn, "FetchPush-v4", "sim", sim_id=sim_id, step_timeout_s=0.0, diagnostics_period_s=0.1)
    listener = Listener(ros_node, sim_id)
    publisher = ros_node.create_publisher(Float64MultiArray, topics.command_topic(sim_id), qos_profiles.COMMAND_QOS)
    wait_for_publishers(ros_node, [topics.step_topic(sim_id)], 30.0, [process])
    assert until(lambda: publisher.get_subscription_count() > 0 and listener.records, 15.0)
    start = listener.records[-1]
    assert (start.episode, start.step) == (0, 0)
    zero = [0.0] * 4
    bad = {
        "wrong_size": [raw_command(0, 0, [0.1] * 5), raw_command(0, 0, [0.1] * 3)],
        "non_finite": [
            raw_command(0, 0, [float("nan"), 0, 0, 0]),
            raw_command(0, 0, [0, 0, 0, float("inf")]),
            raw_command(0, float("-inf"), zero),
        ],
        "out_of_range": [raw_command(0, 0, [1.5, 0, 0, 0]), raw_command(0, 0, [0, 0, 0, -1.01])],
        "malformed": [
            raw_command(0, 0, zero, labels=("episode", "step")),
            raw_command(0.5, 0, zero),
            raw_command(-1, 0, zero),
            Float64MultiArray(),
        ],
        "early": [to_msg(JointCommand(0, 1, np.zeros(4))), to_msg(JointCommand(3, 0, np.zeros(4)))],
    }
    sent = 0
    for messages in bad.values():
        for message in messages:
            # one at a time: a burst beyond the command QoS depth (10) would drop the oldest before they are read
            publisher.publish(message)
            sent += 1
            assert until(lambda n=sent: listener.count("rejected_total") == n, 5.0), f"{listener.diagnostics}"
    expected = {f"rejected_{kind}": len(messages) for kind, messages in bad.items()}
    assert until(lambda: all(listener.count(k) == v for k, v in expected.items()), 10.0), f"{listener.diagnostics}"
    assert listener.count("commands_applied") == 0
    assert [(r.episode, r.step) for r in listener.records if (r.episode, r.step) != (0, 0)] == []
    # a valid command is applied exactly once; its duplicate and an older command are rejected
    action = np.array([0.2, -0.2, 0.1, 1.0])
    publisher.publish(to_msg(JointCommand(0, 0, action)))
    assert until(lambda: any(r.step == 1 for r in listener.records), 10.0)
    publisher.publish(to_msg(JointCommand(0, 0, action)))
    publisher.publish(to_msg(JointCommand(0, 1, action)))
    assert until(lambda: any(r.step == 2 for r in listener.records), 10.0)
    publisher.publish(to_msg(JointCommand(0, 0, action)))  # now stale
    publisher.publish(to_msg(JointCommand(0, 1, action)))  # now a duplicate
    assert until(lambda: listener.count("rejected_duplicate") == 2 and listener.count("rejected_stale") == 1, 10.0), (
        f"{listener.diagnostics}"
    )
    assert listener.count("commands_applied") == 2
    assert [r.step for r in listener.records if r.step > 0] == [1, 2]
    assert float(listener.diagnostics["physics_cpu_s"]) > 0.0  # the first reset and two env steps
    assert process.returncode is None, "the node must survive every input"


def test_truncate_timeout_closes_the_episode_and_republish_keeps_waiting(
    spawn: Callable[..., NodeProcess], ros_node: Any, until: Any
) -> None:
    truncating = start_sim(
        spawn,
        "FetchReach-v4",
        "truncating",
        sim_id="truncating",
        step_timeout_s=0.5,
        timeout_policy="truncate",
        max_timeout_republish=2,
        diagnostics_period_s=0.1,
    )
    waiting = start_sim(
        spawn, "FetchReach-v4", "waiting", sim_id="waiting", step_timeout_s=0.2, diagnostics_period_s=0.1
    )
    truncated_listener = Listener(ros_node, "truncating")
    waiting_listener = Listener(ros_node, "waiting")
    wait_for_publishers(
        ros_node, [topics.step_topic("truncating"), topics.step_topic("waiting")], 30.0, [truncating, waiting]
    )
    records = truncated_listener.records

    def first_whole_episode() -> int | None:
        # The listener may join after the first records (volatile QoS, slow discovery under load): use the
        # first episode of which it saw both the start (step 0, republished while waiting) and the close.
        seen = {(r.episode, r.step) for r in records}
        return next((e for e, s in sorted(seen) if s == 0 and (e, 1) in seen), None)

    assert until(lambda: first_whole_episode() is not None, 20.0), [(r.episode, r.step) for r in records]
    episode = first_whole_episode()
    closing = next(r for r in records if (r.episode, r.step) == (episode, 1))
    start = next(r for r in records if (r.episode, r.step) == (episode, 0))
    assert closing.truncated and not closing.terminated
    assert closing.action.tobytes() == np.zeros(4).tobytes()
    assert closing.observation.tobytes() == start.observation.tobytes()
    assert until(lambda: truncated_listener.count("timeout_truncations") >= 1, 5.0)
    # republish: only step (0, 0) ever, again and again
    assert until(lambda: waiting_listener.count("republished") >= 5, 10.0), waiting_listener.diagnostics
    assert {(r.episode, r.step) for r in waiting_listener.records} == {(0, 0)}
    assert all(
        r.observation.tobytes() == waiting_listener.records[0].observation.tobytes() for r in waiting_listener.records
    )
    assert waiting_listener.count("timeout_truncations") == 0


def test_free_running_steps_at_its_rate_and_holds_the_last_accepted_command(
    spawn: Callable[..., NodeProcess], ros_node: Any, until: Any
) -> None:
    """Free-running: one step per tick at rate_hz without any client; a command for a step already
    published is held and applied on the following ticks, and a stale one is rejected."""
    sim_id = "free"
    rate_hz = 40.0
    process = start_sim(
        spawn, "FetchReach-v4", "sim", sim_id=sim_id, mode="free_running", rate_hz=rate_hz, diagnostics_period_s=0.1
    )
    listener = Listener(ros_node, sim_id)
    publisher = ros_node.create_publisher(Float64MultiArray, topics.command_topic(sim_id), qos_profiles.COMMAND_QOS)
    wait_for_publishers(ros_node, [topics.step_topic(sim_id)], 30.0, [process])
    assert until(lambda: publisher.get_subscription_count() > 0 and len(listener.records) >= 3, 15.0)
    # it advances with nobody commanding, holding the zero action
    first = len(listener.records)
    started = time.monotonic()
    assert until(lambda: len(listener.records) >= first + 40, 10.0)
    # never faster than rate_hz (a slower tick on a loaded machine is no fault of the node's: no lower bound)
    rate = (len(listener.records) - first) / (time.monotonic() - started)
    assert rate < 1.4 * rate_hz, rate
    assert all(r.action.tobytes() == np.zeros(4).tobytes() for r in listener.records[first:])
    # (the first records may repeat one: a new subscriber gets the current record re-sent)
    steps = [(r.episode, r.step) for r in listener.records[first:]]
    assert all(b > a for a, b in itertools.pairwise(steps)), f"records must advance: {steps}"
    # a command for the newest published step is accepted and held from the next tick on (until the
    # episode ends: a new episode starts from the zero action again); sent early in an episode
    assert until(lambda: 2 <= listener.records[-1].step <= 8, 10.0)
    latest = listener.records[-1]
    held = [0.25, -0.5, 0.75, -1.0]
    publisher.publish(raw_command(latest.episode, latest.step, held))
    assert until(lambda: listener.count("commands_accepted") >= 1, 5.0), listener.diagnostics
    after = len(listener.records)
    assert until(lambda: len(listener.records) >= after + 3, 5.0)
    same_episode = [r for r in listener.records[after:] if r.episode == latest.episode]
    assert same_episode, "the episode ended before the held action could be seen"
    assert all(r.action.tolist() == held for r in same_episode)
    # a command for a step long gone is stale: counted, not applied
    publisher.publish(raw_command(latest.episode, 0, [0.0] * 4))
    assert until(lambda: listener.count("rejected_stale") >= 1, 5.0), listener.diagnostics
    assert listener.count("commands_accepted") == 1
    process.send(signal.SIGINT)
    assert process.wait(timeout=30.0) == 0


def _cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as handle:
        fields = handle.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_vanished_client_idles_and_signals_exit_cleanly(
    spawn: Callable[..., NodeProcess], ros_node: Any, signum: int
) -> None:
    sim_id = f"life_{int(signum)}"
    # also checks that config/sim.yaml loads (the -p overrides after it win)
    args = [sys.executable, "-m", "pher_sim_node", "--ros-args", "--params-file", str(CONFIG)]
    process = spawn([*args, "-p", f"sim_id:={sim_id}", "-p", "step_timeout_s:=0.0"], "sim")
    wait_for_publishers(ros_node, [topics.step_topic(sim_id)], 30.0, [process])
    remote = RosGoalEnv(sim_id, context=ros_node.context)
    remote.reset()
    remote.step(np.zeros(4))
    remote.close()  # the client vanishes mid-episode
    time.sleep(0.5)
    before = _cpu_seconds(process.pid)
    time.sleep(1.5)
    assert _cpu_seconds(process.pid) - before < 0.25, "a waiting sim must sleep, not spin"
    assert process.returncode is None
    process.send(signum)
    assert process.wait(timeout=30.0) == 0
    assert "Traceback" not in process.log()


@pytest.mark.parametrize(
    ("env_id", "why"),
    [
        ("NoSuchEnv-v0", "supported ids: .*FetchPush-v4"),
        ("CartPole-v1", "is not a goal environment: observation space is Box"),
    ],
)
def test_unsupported_env_id_fails_with_one_clear_line(env_id: str, why: str) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "pher_sim_node", "--ros-args", "-p", f"env_id:={env_id}"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert env_id in lines[0] and re.search(why, lines[0]), lines[0]
    assert "Traceback" not in result.stderr + result.stdout


@pytest.mark.parametrize(
    ("env_id", "env_module", "why"),
    [
        ("PherTestPointReach-v0", "no_such_module_here", "env module 'no_such_module_here' cannot be imported"),
        ("PherTestBadScalarReward-v0", "tests.pher_sim_node.goal_envs", "compute_reward is not vectorised"),
    ],
)
def test_a_bad_env_module_or_env_fails_with_one_clear_line(env_id: str, env_module: str, why: str) -> None:
    """``env_module:=`` is imported before the env is made; what it cannot give is refused with exit 2."""
    result = subprocess.run(
        [sys.executable, "-m", "pher_sim_node", "--ros-args", "-p", f"env_id:={env_id}", "-p", f"env_module:={env_module}"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and why in lines[0], result.stderr


@pytest.mark.parametrize(
    ("parameter", "message"),
    [
        ("timeout_policy:=sometimes", "timeout_policy must be one of"),
        ("seed:=abc", "seed"),
        ("sim_id:=Bad-Id", "sim_id"),
        ("tools_rate_hz:=-1.0", "tools_rate_hz must be >= 0"),
    ],
)
def test_bad_parameter_fails_with_one_clear_line(parameter: str, message: str) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "pher_sim_node", "--ros-args", "-p", "env_id:=FetchReach-v4", "-p", parameter],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in result.stderr, result.stderr


def test_spec_goal_joint_states_clock_and_reset_service(
    spawn: Callable[..., NodeProcess], ros_node: Any, until: Any
) -> None:
    sim_id = "topics"
    process = start_sim(spawn, "HandManipulateBlockRotateZ-v1", "sim", sim_id=sim_id, seed=9)
    received: dict[str, list[Any]] = {"spec": [], "goal": [], "joints": [], "clock": [], "steps": []}
    ros_node.create_subscription(String, topics.spec_topic(sim_id), received["spec"].append, qos_profiles.LATCHED_QOS)
    ros_node.create_subscription(
        PoseStamped, topics.goal_topic(sim_id), received["goal"].append, qos_profiles.LATCHED_QOS
    )
    ros_node.create_subscription(
        JointState, topics.joint_states_topic(sim_id), received["joints"].append, qos_profiles.SENSOR_QOS
    )
    ros_node.create_subscription(Clock, topics.clock_topic(sim_id), received["clock"].append, qos_profiles.CLOCK_QOS)
    ros_node.create_subscription(
        Float64MultiArray, topics.step_topic(sim_id), received["steps"].append, qos_profiles.STEP_QOS
    )
    publisher = ros_node.create_publisher(Float64MultiArray, topics.command_topic(sim_id), qos_profiles.COMMAND_QOS)
    wait_for_publishers(ros_node, [topics.spec_topic(sim_id), topics.joint_states_topic(sim_id)], 30.0, [process])
    assert until(lambda: received["spec"] and received["goal"] and received["steps"], 15.0)
    spec = EnvSpec.from_msg(received["spec"][-1])
    assert (spec.env_id, spec.seed, spec.action_size, spec.goal_size) == ("HandManipulateBlockRotateZ-v1", 9, 20, 7)
    first = StepRecord.from_msg(received["steps"][-1], spec.sizes)
    goal = received["goal"][-1].pose
    assert [goal.position.x, goal.position.y, goal.position.z] == first.desired_goal[:3].tolist()
    assert [goal.orientation.w, goal.orientation.x, goal.orientation.y, goal.orientation.z] == first.desired_goal[
        3:
    ].tolist()
    assert until(lambda: publisher.get_subscription_count() > 0, 10.0)
    for step in range(3):
        publisher.publish(to_msg(JointCommand(0, step, np.full(20, 0.1))))
        assert until(lambda s=step: any(StepRecord.from_msg(m).step == s + 1 for m in received["steps"]), 10.0)
    assert until(lambda: received["joints"] and received["clock"], 5.0)
    joints = received["joints"][-1]
    assert list(joints.name) == list(spec.joint_names)
    assert len(joints.position) == len(joints.velocity) == len(joints.effort) == len(spec.joint_names)
    # simulated time = applied steps x dt (the clock is best effort, so wait for the latest one)
    assert until(lambda: received["clock"][-1].clock.nanosec == round(3 * spec.dt * 1e9), 5.0), received["clock"][-1]
    assert received["clock"][-1].clock.sec == 0
    client = ros_node.create_client(Trigger, topics.reset_service(sim_id))
    assert client.wait_for_service(timeout_sec=10.0)
    future = client.call_async(Trigger.Request())
    assert until(future.done, 10.0)
    assert future.result().success and future.result().message == "episode 1"
    assert until(lambda: any(StepRecord.from_msg(m).episode == 1 for m in received["steps"]), 10.0)
    assert until(lambda: received["goal"][-1].pose.position.x != goal.position.x, 5.0)


def _seconds(clock: Clock) -> float:
    return float(clock.clock.sec + clock.clock.nanosec * 1e-9)


def test_tools_rate_hz_limits_joint_states_and_clock_and_still_sends_the_latest_state(
    spawn: Callable[..., NodeProcess], ros_node: Any, until: Any
) -> None:
    """``tools_rate_hz``: joint_states and clock at most that often (wall time) while the sim steps fast,
    and once it idles the skipped latest state still arrives (the clock ends at applied steps x dt)."""
    sim_id = "tools_rate"
    process = start_sim(spawn, "FetchReach-v4", "sim", sim_id=sim_id, tools_rate_hz=2.0)
    joints: list[tuple[float, JointState]] = []
    clocks: list[Clock] = []
    ros_node.create_subscription(
        JointState,
        topics.joint_states_topic(sim_id),
        lambda m: joints.append((time.monotonic(), m)),
        qos_profiles.SENSOR_QOS,
    )
    ros_node.create_subscription(Clock, topics.clock_topic(sim_id), clocks.append, qos_profiles.CLOCK_QOS)
    wait_for_publishers(ros_node, [topics.spec_topic(sim_id), topics.joint_states_topic(sim_id)], 30.0, [process])
    env = RosGoalEnv(sim_id, context=ros_node.context)
    try:
        env.reset()
        dt = env.sim_spec.dt
        start = time.monotonic()
        steps = 40
        for _ in range(steps):
            env.step(np.zeros(4))
        elapsed = time.monotonic() - start
    finally:
        env.close()
    # the trailing publish (1 / tools_rate_hz after the last step) carries the latest state: the clock at steps x dt
    assert until(lambda: clocks and _seconds(clocks[-1]) == pytest.approx(steps * dt, abs=1e-6), 10.0), clocks[-1:]
    during = [stamp for stamp, _ in joints if start <= stamp <= start + elapsed]
    assert len(during) <= 2 * elapsed + 2, (len(during), elapsed)  # at most 2 Hz (+ the edges), not ~every step
    assert len(joints[-1][1].position) == len(joints[-1][1].name) > 0


def _gl_works() -> str | None:
    probe = subprocess.run(
        [
            sys.executable,
            "-c",
            "from pher_sim_node.config import SimConfig; from pher_sim_node.core import SimCore;"
            "SimCore(SimConfig('FetchReach-v4', render_size=(32, 24))).render()",
        ],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")},
    )
    return None if probe.returncode == 0 else probe.stderr.strip().splitlines()[-1]


def test_camera_images(spawn: Callable[..., NodeProcess], ros_node: Any, until: Any) -> None:
    problem = _gl_works()
    if problem is not None:
        pytest.skip(f"no offscreen GL backend works here (MUJOCO_GL=egl): {problem}")
    sim_id = "camera"
    process = start_sim(
        spawn,
        "FetchReach-v4",
        "sim",
        sim_id=sim_id,
        camera_enabled=True,
        camera_width=64,
        camera_height=48,
        camera_rate_hz=20.0,
        step_timeout_s=0.1,
    )
    images: list[Image] = []
    ros_node.create_subscription(Image, topics.image_topic(sim_id), images.append, qos_profiles.SENSOR_QOS)
    wait_for_publishers(ros_node, [topics.image_topic(sim_id)], 30.0, [process])
    remote = RosGoalEnv(sim_id, context=ros_node.context)
    remote.reset()
    for _ in range(10):
        remote.step(np.zeros(4))
        time.sleep(0.06)
    assert until(lambda: bool(images), 10.0)
    image = images[-1]
    assert (image.width, image.height, image.encoding, image.step) == (64, 48, "rgb8", 192)
    assert len(image.data) == 64 * 48 * 3 and max(image.data) > 0
    remote.close()


# The sim's real entry point, with Node.destroy_node replaced by a native wait that keeps the GIL: the
# shape of the Fast DDS deadlock seen in rcl_node_fini (rclpy holds the GIL there).
DEADLOCKED_TEARDOWN = (
    "import ctypes, sys\n"
    "import rclpy.node\n"
    "def destroy_node_deadlocked(self):\n"
    "    while True:\n"
    "        ctypes.PyDLL(None).sleep(60)\n"
    "rclpy.node.Node.destroy_node = destroy_node_deadlocked\n"
    "from pher_sim_node.__main__ import main\n"
    "sys.exit(main(sys.argv))\n"
)


def test_a_deadlocked_ros_teardown_still_ends_the_sim_with_exit_0(
    spawn: Callable[..., NodeProcess], ros_node: Any
) -> None:
    """A sim that never comes back from ``Node.destroy_node`` after SIGINT (a Fast DDS deadlock, about 1 in 200
    stack stops) is ended by the teardown watchdog with its own exit code, inside run_stack's 10 s (rather than
    killed by the stop timeout, stop exit code -9, the run reported unclean), and its log says where it was stuck."""
    sim_id = "deadlocked_teardown"
    process = spawn([sys.executable, "-c", DEADLOCKED_TEARDOWN, "--ros-args", "-p", "env_id:=FetchReach-v4",
                     "-p", f"sim_id:={sim_id}"], "sim")  # fmt: skip
    wait_for_publishers(ros_node, [topics.step_topic(sim_id)], 30.0, [process])
    process.send(signal.SIGINT)
    assert process.wait(timeout=30.0) == 0, process.log()[-3000:]
    # the watchdog ended it: its dump names where the teardown was stuck (so the patch was in force)
    assert "in destroy_node_deadlocked" in process.log()
