"""One rclpy message of every type the recorder writes, in the shapes that matter for CDR compatibility."""

from __future__ import annotations

import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from pher_msgs_py import EnvSpec, JointCommand, LearnerStats, PolicyStats, StepRecord, WeightsPayload
from pher_msgs_py.ros_messages import to_msg


def step_record(episode: int, step: int, done: bool, seed: int = 0) -> StepRecord:
    rng = np.random.default_rng([seed, episode, step])
    return StepRecord(
        episode=episode,
        step=step,
        observation=rng.normal(size=10),
        achieved_goal=rng.normal(size=3),
        desired_goal=np.arange(3.0) + episode,
        action=np.zeros(4) if step == 0 else rng.uniform(-1, 1, size=4),
        reward=0.0 if step == 0 else -1.0,
        terminated=False,
        truncated=done,
        is_success=bool(step % 2),
    )


def joint_state(names: int, velocity: bool, effort: bool, frame_id: str = "") -> JointState:
    message = JointState()
    message.header.frame_id = frame_id
    message.header.stamp.sec = 7
    message.name = [f"joint_{i}" for i in range(names)]
    message.position = [0.5 * i for i in range(names)]
    message.velocity = [1.5 * i for i in range(names)] if velocity else []
    message.effort = [-0.25 * i for i in range(names)] if effort else []
    return message


def spec(sim_id: str = "sim_a") -> EnvSpec:
    return EnvSpec(
        sim_id=sim_id, env_id="Fake-v0", seed=3, observation_size=10, goal_size=3, action_size=4,
        action_names=("dx", "dy", "dz", "grip"), action_low=(-1.0,) * 4, action_high=(1.0,) * 4,
        max_episode_steps=5, dt=0.04,
    )  # fmt: skip


def every_recorded_type() -> list[tuple[str, str, object]]:
    """``(topic, msgtype, rclpy message)``, including the shapes Fast CDR and rosbags disagree on."""
    goal = PoseStamped()
    goal.header.frame_id = "world"
    goal.pose.position.x = 1.25
    goal.pose.orientation.w = 1.0
    diagnostics = DiagnosticArray()
    diagnostics.status = [
        DiagnosticStatus(name="sim", message="ok", hardware_id="h", values=[KeyValue(key="k", value="v")])
    ]
    weights = to_msg(WeightsPayload(7, {"layer.weight": np.ones((2, 3), dtype=np.float32)}, {"note": "x"}))
    cases: list[tuple[str, str, object]] = [
        ("/pher/sim_a/step", "std_msgs/msg/Float64MultiArray", to_msg(step_record(0, 0, False))),
        ("/pher/sim_a/joint_command", "std_msgs/msg/Float64MultiArray", to_msg(JointCommand(0, 0, np.full(4, 0.5)))),
        ("/pher/sim_a/spec", "std_msgs/msg/String", to_msg(spec())),
        ("/pher/sim_a/goal", "geometry_msgs/msg/PoseStamped", goal),
        ("/pher/learner/stats", "std_msgs/msg/Float64MultiArray", to_msg(LearnerStats(updates=3, mean_q=math.nan))),
        ("/pher/policy/stats", "std_msgs/msg/Float64MultiArray", to_msg(PolicyStats(commands_sent=2))),
        ("/pher/policy/weights", "std_msgs/msg/UInt8MultiArray", weights),
        ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", diagnostics),
        ("/pher/sim_a/clock", "rosgraph_msgs/msg/Clock", Clock()),
        ("/empty_string", "std_msgs/msg/String", String(data="")),
        ("/empty_array", "std_msgs/msg/Float64MultiArray", Float64MultiArray()),
    ]
    for names in (0, 1, 2, 20):
        for velocity in (False, True):
            for effort in (False, True):
                cases.append(
                    (f"/pher/js_{names}_{int(velocity)}_{int(effort)}/joint_states", "sensor_msgs/msg/JointState",
                     joint_state(names, velocity, effort, "world" if names % 2 else ""))
                )  # fmt: skip
    return cases
