"""rclpy helpers the learner and policy nodes share: the config as ROS parameters, the executor, and signal
handling that keeps the context valid until shutdown work is done. (String-array parameters, which the sim node
reads too: :func:`pher_msgs_py.parameters.string_list`.)"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable

from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.node import Node

from pher_learner_node.config import ConfigError, LearnerConfig
from pher_learner_node.params import ParameterError, flatten, unflatten
from pher_learner_node.stack.roles import check_host_label, check_run_id
from pher_msgs_py.parameters import NodeParameterError

NODE_CONFIG_ERRORS = (ConfigError, ParameterError, NodeParameterError, ParameterException)
"""What a bad parameter raises while a node declares and reads its config (out of range, unknown, or of the
wrong type for rclpy): the node prints one line and exits with ``ExitCode.CONFIG_ERROR`` (2), which the
supervisor never respawns."""


def declare_learner_config(node: Node, base: LearnerConfig | None = None) -> LearnerConfig:
    """Declare every LearnerConfig field as a ROS parameter (default: ``base``'s value, else the
    default config's) and read the config back."""
    start = base if base is not None else LearnerConfig()
    defaults = flatten(start)
    for name, value in defaults.items():
        node.declare_parameter(name, value)
    return unflatten(LearnerConfig, {name: node.get_parameter(name).value for name in defaults}, base=start)


def run_id_parameter(node: Node) -> str:
    """The node's ``run_id`` parameter ("" for a single-host run), checked like run_stack's ``--run-id``."""
    run_id = str(node.declare_parameter("run_id", "").value)
    return _checked(check_run_id, run_id, "parameter run_id") if run_id else run_id


def host_label_parameter(node: Node) -> str:
    """The learner's ``host_label`` parameter (default ``local``), checked like run_stack's ``--host-label``."""
    return _checked(check_host_label, str(node.declare_parameter("host_label", "local").value), "parameter host_label")


def _checked(check: Callable[[str, str], str], value: str, what: str) -> str:
    try:
        return check(value, what)
    except ValueError as error:
        raise NodeParameterError(str(error)) from None


def make_executor() -> Executor:
    """rclpy's C++ EventsExecutor (far less Python per callback), else the SingleThreadedExecutor."""
    try:
        from rclpy.experimental.events_executor import EventsExecutor

        return EventsExecutor()
    except ImportError:
        return SingleThreadedExecutor()


def stop_on_signals() -> threading.Event:
    """SIGINT/SIGTERM set the returned event (the spin loops poll it; rclpy's own handlers are off, so
    the context stays valid until the node has finished its shutdown work)."""
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return stop
