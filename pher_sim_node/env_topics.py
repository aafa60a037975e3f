"""One env's own topics beyond the step stream: spec, goal, joint_states, clock and camera image.

Both sim nodes use it: :class:`~pher_sim_node.node.SimNode` (one env, its own step topic) and
:class:`~pher_sim_node.batch_node.SimBatchNode` (several envs, one step batch), so a sim looks the same to
tools whichever process steps it. After every published step record the node calls :meth:`after_records`:

- ``/pher/<sim>/goal`` (latched) at each episode start, and the latched spec again when the seed changed;
- ``joint_states`` and ``clock`` of the current state, each only while someone subscribes; with
  ``tools_rate_hz`` > 0 at most that often (wall time), the skipped latest state being sent once the sim
  idles (:meth:`publish_pending_tools`);
- a camera frame at most ``camera_rate_hz`` when rendering is on.
"""

from __future__ import annotations

import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import String

from pher_msgs_py import StepRecord, qos_profiles, topics
from pher_msgs_py.ros_messages import to_msg
from pher_sim_node.core import SimCore


def to_time(seconds: float) -> tuple[int, int]:
    """Seconds → ``(sec, nanosec)`` of a ROS time stamp."""
    whole = int(seconds)
    return whole, round((seconds - whole) * 1e9) % 1_000_000_000


class EnvTopics:
    """The publishers of one env's spec, goal, joint_states, clock and image (see the module docstring)."""

    def __init__(
        self, node: Node, core: SimCore, tools_rate_hz: float, camera_rate_hz: float, render: bool = False
    ) -> None:
        sim_id = core.spec.sim_id
        self.core = core
        self.spec_pub = node.create_publisher(String, topics.spec_topic(sim_id), qos_profiles.LATCHED_QOS)
        self.joint_pub = (
            node.create_publisher(JointState, topics.joint_states_topic(sim_id), qos_profiles.SENSOR_QOS)
            if core.spec.joint_states
            else None
        )
        """None for an env without a MuJoCo model: no joint_states topic (the spec says ``joint_states: false``)."""
        self.goal_pub = node.create_publisher(PoseStamped, topics.goal_topic(sim_id), qos_profiles.LATCHED_QOS)
        self.clock_pub = node.create_publisher(Clock, topics.clock_topic(sim_id), qos_profiles.CLOCK_QOS)
        self.image_pub = (
            node.create_publisher(Image, topics.image_topic(sim_id), qos_profiles.SENSOR_QOS) if render else None
        )
        self._camera_period_s = 1.0 / camera_rate_hz if camera_rate_hz > 0 else 0.0
        self._joint_msg = JointState()
        self._joint_msg.name = list(core.spec.joint_names)
        self._clock_msg = Clock()
        self._last_frame_time = 0.0
        self._tools_period_s = 1.0 / tools_rate_hz if tools_rate_hz > 0 else 0.0
        self.tools_due = 0.0
        """Monotonic time from which joint_states/clock may be published again."""
        self.tools_pending = False
        """A step's joint_states/clock were skipped (sent once the sim is idle)."""
        self._logged_spec_seed = -1
        self.publish_spec()

    def after_records(self, records: tuple[StepRecord, ...]) -> None:
        """The derived topics after ``records`` (this env's, just published on the step stream)."""
        if not records:
            return
        stamp = to_time(self.core.sim_time_s)
        if any(record.step == 0 for record in records):
            self.publish_goal(stamp)
            if self.core.spec.seed != self._logged_spec_seed:
                self.publish_spec()
        if self._tools_period_s == 0.0:
            self.publish_tools(stamp)
        else:
            self.tools_pending = True
            if time.monotonic() >= self.tools_due:
                self.publish_tools(stamp)
        if self.image_pub is not None:
            self.publish_image(stamp)

    def status(self, node_name: str, note: str = "") -> DiagnosticStatus:
        """This env's ``/diagnostics`` status (``hardware_id`` = sim id): the core's counters, the current
        episode and step, and the physics thread CPU (``physics_cpu_s``). Level WARN once the env has failed
        (``env_failures`` > 0), the message then naming the last failure."""
        core = self.core
        sim_id = core.spec.sim_id
        message = f"{core.config.mode.value} episode {core.current.episode} step {core.current.step}{note}"
        failures = core.counters.env_failures
        if failures:
            message += f"; {failures} env failure{'s' if failures > 1 else ''}, last at {core.last_failure}"
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if failures else DiagnosticStatus.OK,
            name=f"{node_name}: {sim_id}",
            hardware_id=sim_id,
            message=message,
        )
        values = dict(core.counters.as_dict())
        values.update(episode=core.current.episode, step=core.current.step)
        status.values = [KeyValue(key=key, value=str(value)) for key, value in values.items()]
        status.values.append(KeyValue(key="physics_cpu_s", value=repr(core.counters.physics_cpu_s)))
        return status

    def publish_pending_tools(self, now: float) -> None:
        """Idle: send the latest state if the rate limit skipped it and its time has come."""
        if self.tools_pending and now >= self.tools_due:
            self.publish_tools()

    def publish_tools(self, stamp: tuple[int, int] | None = None) -> None:
        """joint_states and clock of the current state, each only while someone subscribes."""
        if stamp is None:
            stamp = to_time(self.core.sim_time_s)
        self.tools_pending = False
        self.tools_due = time.monotonic() + self._tools_period_s
        if self.clock_pub.get_subscription_count() > 0:
            self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = stamp
            self.clock_pub.publish(self._clock_msg)
        if self.joint_pub is not None and self.joint_pub.get_subscription_count() > 0:
            self.publish_joint_state(stamp)

    def publish_spec(self) -> None:
        self.spec_pub.publish(to_msg(self.core.spec))
        self._logged_spec_seed = self.core.spec.seed

    def publish_goal(self, stamp: tuple[int, int]) -> None:
        position, quaternion = self.core.goal_pose()
        goal = PoseStamped()
        goal.header.frame_id = "world"
        goal.header.stamp.sec, goal.header.stamp.nanosec = stamp
        goal.pose.position.x, goal.pose.position.y, goal.pose.position.z = (float(v) for v in position)
        w, x, y, z = (float(v) for v in quaternion)
        goal.pose.orientation.w, goal.pose.orientation.x = w, x
        goal.pose.orientation.y, goal.pose.orientation.z = y, z
        self.goal_pub.publish(goal)

    def publish_joint_state(self, stamp: tuple[int, int]) -> None:
        if self.joint_pub is None:
            return
        _names, position, velocity, effort = self.core.joint_state()
        message = self._joint_msg
        message.header.stamp.sec, message.header.stamp.nanosec = stamp
        # velocity and effort always have len(position): rosbags cannot read rclpy's CDR of empty ones.
        message.position = position.tolist()
        message.velocity = velocity.tolist()
        message.effort = effort.tolist()
        self.joint_pub.publish(message)

    def publish_image(self, stamp: tuple[int, int]) -> None:
        now = time.monotonic()
        if self.image_pub is None or now - self._last_frame_time < self._camera_period_s:
            return
        self._last_frame_time = now
        frame = self.core.render()
        if frame is None:
            return
        image = Image()
        image.header.frame_id = "camera"
        image.header.stamp.sec, image.header.stamp.nanosec = stamp
        image.height, image.width = int(frame.shape[0]), int(frame.shape[1])
        image.encoding = "rgb8"
        image.step = image.width * 3
        image.data = np.ascontiguousarray(frame[:, :, :3]).tobytes()
        self.image_pub.publish(image)
