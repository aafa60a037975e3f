"""The robot bridge node: a :class:`~pher_sim_node.robot.Robot` on the sim side of the contract, in real time.

```
python -m pher_sim_node.robot_bridge_node --ros-args -p robot:=my_package.my_robot:MyRobot -p sim_id:=arm_0 \
    -p rate_hz:=25.0 -p command_timeout_s:=0.5 -p timeout_action:=zero
```

``robot`` names the class as ``MODULE:CLASS``; it is constructed as ``CLASS(node)`` with this rclpy node, so it can
declare parameters of its own and subscribe to its driver's topics (their callbacks run on the executor thread,
while :class:`~pher_sim_node.robot_bridge.BridgeCore` calls the robot from the control thread: guard shared state
with a lock). The node publishes ``/pher/<sim_id>/spec`` (latched, ``mode`` ``free_running``) and
``/pher/<sim_id>/step``, reads ``/pher/<sim_id>/joint_command`` and the e-stop (``std_msgs/Bool``, reliable, on
``estop_topic``, default ``/pher/<sim_id>/estop``), serves ``/pher/<sim_id>/reset`` (the next tick starts a new
episode) and publishes its counters and rate and latency statistics on ``/diagnostics`` (status
``pher_robot_bridge: <sim_id>``, WARN while the e-stop is engaged or the command is stale).

Threads: the control thread ticks the core every ``1 / rate_hz`` s (monotonic clock, no drift: a late tick is
not made up, it is counted as an overrun); the executor thread takes commands, the e-stop, the reset service and
the diagnostics timer. A lock orders the two on the core. Exit codes: 0 after SIGINT/SIGTERM; 2 for a bad
parameter or a robot class that cannot be imported or built (one line); 1 if the robot raised during a tick.
The process life cycle is :func:`pher_msgs_py.node_lifecycle.run_node`'s, as the sim, learner and policy nodes'
(the ROS teardown under the teardown watchdog).
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from types import FrameType
from typing import TYPE_CHECKING, Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Bool, Float64MultiArray, String
from std_srvs.srv import Trigger

from pher_msgs_py import ContractError, JointCommand, qos_profiles, topics
from pher_msgs_py.exit_codes import ExitCode
from pher_msgs_py.ros_messages import to_msg
from pher_sim_node.robot import Robot
from pher_sim_node.robot_bridge import ACCEPTED, BridgeConfig, BridgeCore, CommandResult, TimeoutAction

if TYPE_CHECKING:
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

NODE_NAME = "pher_robot_bridge"
USAGE = ("usage: pher-robot-bridge --ros-args -p robot:=MODULE:CLASS [-p sim_id:=ID] [-p rate_hz:=HZ] "
         "[-p command_timeout_s:=S] [-p timeout_action:=zero|hold] [-p estop_topic:=TOPIC] [-p start_estopped:=BOOL] "
         "[-p seed:=N] [-p first_episode:=N] [-p diagnostics_period_s:=S]")  # fmt: skip
"""What ``--help`` prints first (then the module docstring); the parameters are docs/your_robot.md's table."""
ESTOP_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
"""Reliable and volatile: compatible with any publisher (``ros2 topic pub``'s default, or a latched one)."""


def load_robot_class(path: str) -> type[Robot]:
    """``MODULE:CLASS`` → the class; ``ValueError`` with one line if it is not importable or not a Robot."""
    module_name, _, class_name = path.partition(":")
    if not module_name or not class_name:
        raise ValueError(f"parameter robot must be MODULE:CLASS, got {path!r}")
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        raise ValueError(f"parameter robot: cannot import {module_name}: {error}") from None
    robot_class = getattr(module, class_name, None)
    if not (isinstance(robot_class, type) and issubclass(robot_class, Robot)):
        raise ValueError(f"parameter robot: {path} is not a subclass of pher_sim_node.robot.Robot")
    return robot_class


class RobotBridgeNode:
    """Parameters, publishers and subscriptions around a :class:`BridgeCore`; :meth:`run` ticks until stopped."""

    def __init__(self, node: Node) -> None:
        self.node = node
        declared: dict[str, Any] = {"robot": "", "sim_id": "robot_0", "seed": 0, "first_episode": 0,
                                    "timeout_action": TimeoutAction.ZERO.value, "estop_topic": "",
                                    "start_estopped": False}  # fmt: skip
        values = {name: node.declare_parameter(name, default).value for name, default in declared.items()}
        for name, default in {"rate_hz": 25.0, "command_timeout_s": 0.5, "diagnostics_period_s": 1.0}.items():
            value = node.declare_parameter(name, default, ParameterDescriptor(dynamic_typing=True)).value
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"parameter {name} must be a number, got {value!r}")
            values[name] = float(value)
        choices = [action.value for action in TimeoutAction]
        if values["timeout_action"] not in choices:
            raise ValueError(f"parameter timeout_action must be one of {choices}, got {values['timeout_action']!r}")
        if not values["diagnostics_period_s"] > 0:
            raise ValueError(f"parameter diagnostics_period_s must be > 0, got {values['diagnostics_period_s']}")
        config = BridgeConfig(
            sim_id=values["sim_id"],
            rate_hz=values["rate_hz"],
            command_timeout_s=values["command_timeout_s"],
            timeout_action=TimeoutAction(values["timeout_action"]),
            seed=values["seed"],
            first_episode=values["first_episode"],
            start_estopped=values["start_estopped"],
        )
        robot_class = load_robot_class(values["robot"])
        try:
            robot = robot_class(node)  # type: ignore[call-arg]
        except Exception as error:
            raise ValueError(f"parameter robot: {values['robot']}({NODE_NAME}) failed: {error}") from error
        self.core = BridgeCore(robot, config)
        self.lock = threading.Lock()
        self._stopping = threading.Event()
        sim_id = config.sim_id
        self.estop_topic = values["estop_topic"] or f"{topics.sim_namespace(sim_id)}/estop"
        spec_pub = node.create_publisher(String, topics.spec_topic(sim_id), qos_profiles.LATCHED_QOS)
        spec_pub.publish(to_msg(self.core.spec))
        self.step_pub = node.create_publisher(Float64MultiArray, topics.step_topic(sim_id), qos_profiles.STEP_QOS)
        self.diagnostics_pub = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS_TOPIC, 10)
        node.create_subscription(
            Float64MultiArray, topics.command_topic(sim_id), self._on_command, qos_profiles.COMMAND_QOS
        )
        node.create_subscription(Bool, self.estop_topic, self._on_estop, ESTOP_QOS)
        node.create_service(Trigger, topics.reset_service(sim_id), self._on_reset)
        node.create_timer(values["diagnostics_period_s"], self.publish_diagnostics)
        node.get_logger().info(
            f"{values['robot']} as /pher/{sim_id} ({self.core.spec.env_id}, {config.rate_hz:g} Hz, command timeout "
            f"{config.command_timeout_s:g} s → {config.timeout_action.value}, e-stop on {self.estop_topic}"
            f"{', engaged' if config.start_estopped else ''})"
        )

    # ---- executor thread ----------------------------------------------------------------------------------
    def _on_command(self, message: Float64MultiArray) -> None:
        now = time.monotonic()
        try:
            command = JointCommand.from_msg(message, self.core.spec.action_size)
        except ContractError as error:
            with self.lock:
                self.core.count_malformed(error.violation)
            self.node.get_logger().warning(f"rejected command: {error}", throttle_duration_sec=1.0)
            return
        with self.lock:
            result = self.core.on_command(command.episode, command.step, command.action, now)
        if result not in ACCEPTED and result is not CommandResult.ESTOPPED:
            self.node.get_logger().warning(
                f"command for ({command.episode}, {command.step}) {result.value}", throttle_duration_sec=1.0
            )

    def _on_estop(self, message: Bool) -> None:
        with self.lock:
            changed = self.core.set_estop(bool(message.data), time.monotonic())
        if changed:
            state = "ENGAGED: no command is applied" if message.data else "cleared: commands are applied again"
            self.node.get_logger().warning(f"e-stop {state}")
            self.publish_diagnostics()

    def _on_reset(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self.lock:
            self.core.request_reset()
        response.success, response.message = True, "a new episode starts at the next tick"
        return response

    def publish_diagnostics(self) -> None:
        with self.lock:
            values = self.core.statistics.values()
            self.core.statistics.clear_window()
            estopped, timed_out = self.core.estopped, self.core.timed_out
            current = self.core.current
        values["estop"] = float(estopped)
        values["episode"] = float(current.episode) if current is not None else -1.0
        values["step"] = float(current.step) if current is not None else -1.0
        level = DiagnosticStatus.WARN if estopped or timed_out else DiagnosticStatus.OK
        message = "e-stop engaged" if estopped else "command stale (timeout action)" if timed_out else "running"
        status = DiagnosticStatus(
            level=level,
            name=f"{NODE_NAME}: {self.core.config.sim_id}",
            message=message,
            hardware_id=self.core.config.sim_id,
            values=[KeyValue(key=key, value=repr(value)) for key, value in values.items()],
        )
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.node.get_clock().now().to_msg()
        self.diagnostics_pub.publish(array)

    # ---- control thread ------------------------------------------------------------------------------------
    def run(self) -> None:
        """Tick every period until :meth:`stop`; a tick's records are published at once."""
        period = self.core.config.period_s
        next_tick = time.monotonic()
        while not self._stopping.wait(max(0.0, next_tick - time.monotonic())):
            now = time.monotonic()
            with self.lock:
                records = self.core.tick(now)
            for record in records:
                self.step_pub.publish(to_msg(record))
            next_tick = max(next_tick + period, now)

    def stop(self) -> None:
        self._stopping.set()

    def destroy(self) -> None:
        with contextlib.suppress(Exception):
            self.core.robot.close()
        self.node.destroy_node()


@dataclass
class _Running:
    """A bridge and what runs it; the executor and threads are started by :func:`_serve`."""

    bridge: RobotBridgeNode
    executor: SingleThreadedExecutor | None = None
    threads: list[threading.Thread] = field(default_factory=list)


def main(argv: list[str] | None = None) -> int:
    """:func:`pher_msgs_py.node_lifecycle.run_node` with the bridge's make (node, then robot), serve and destroy."""
    arguments = sys.argv if argv is None else argv
    own = arguments[1 : arguments.index("--ros-args")] if "--ros-args" in arguments else arguments[1:]
    if "-h" in own or "--help" in own:  # before rclpy: nothing is started
        print(USAGE + "\n\n" + (__doc__ or ""))
        return ExitCode.OK
    stop = threading.Event()

    def _on_signal(_signum: int, _frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    from pher_msgs_py.node_lifecycle import run_node
    from pher_msgs_py.ros_env import ensure_ros_isolation

    ensure_ros_isolation()
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    context = rclpy.context.Context()
    rclpy.init(args=arguments, context=context, signal_handler_options=SignalHandlerOptions.NO)

    def make() -> _Running:
        node = Node(NODE_NAME, context=context)
        try:
            return _Running(RobotBridgeNode(node))
        except BaseException:  # a bad parameter or robot: the node is destroyed here, as nothing else holds it
            node.destroy_node()
            raise

    return run_node(
        NODE_NAME, make, functools.partial(_serve, stop=stop, context=context),
        config_errors=(ValueError, TypeError, rclpy.exceptions.ParameterException),
        destroy=_destroy, shutdown=context.try_shutdown, interrupts=(),
    )  # fmt: skip


def _serve(running: _Running, stop: threading.Event, context: Context) -> int:
    """Spin and tick until a signal (OK) or a dead thread, the robot's exception named (FAILURE)."""
    from rclpy.executors import SingleThreadedExecutor

    from pher_msgs_py.node_lifecycle import spin_executor, watch_threads

    bridge = running.bridge
    failures: list[BaseException] = []
    executor = running.executor = SingleThreadedExecutor(context=context)
    executor.add_node(bridge.node)

    def control() -> None:
        try:
            bridge.run()
        except BaseException as error:
            failures.append(error)
            raise

    running.threads = [threading.Thread(target=spin_executor, args=(executor,), name="executor", daemon=True),
                       threading.Thread(target=control, name="control", daemon=True)]  # fmt: skip
    if watch_threads(running.threads, stop, 0.2):
        return ExitCode.OK
    reason = f": {type(failures[0]).__name__}: {failures[0]}" if failures else ""
    print(f"{NODE_NAME}: error: a worker thread died{reason}", file=sys.stderr)
    return ExitCode.FAILURE


def _destroy(running: _Running) -> None:
    """Stop the control loop, the executor and both threads, then close the robot and destroy the node."""
    from pher_msgs_py.node_lifecycle import stop_threads

    running.bridge.stop()
    stop_threads(running.executor, running.threads)
    running.bridge.destroy()


if __name__ == "__main__":
    sys.exit(main())
