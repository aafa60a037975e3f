"""Entry point: ``python -m pher_sim_node --ros-args -p env_id:=FetchPush-v4 ...`` (console script ``pher-sim-node``).

Exit codes: 0 after SIGINT/SIGTERM (within 2 s, no traceback); 2 for a bad parameter or an unsupported env id
(one line on stderr naming the problem: for an env, the goal-env rule it breaks); 1 if a worker thread
died, for example on :class:`~pher_sim_node.outcomes.EnvResetError` (an env that cannot reset; after the thread's
traceback, a last stderr line names it), which a supervisor answers with a respawn. Before it ends so, the process
publishes its ``/diagnostics`` once more, so that the counters since the last periodic report (the env failure
that preceded a failed reset, say) reach the supervisor. The ROS teardown runs
under :func:`pher_msgs_py.teardown.arm_teardown_watchdog`: should it hang in the middleware, the process
still ends with its exit code after 5 s, its log ending with every thread's stack.
"""

from __future__ import annotations

import functools
import os
import signal
import sys
import threading
from dataclasses import dataclass, field
from types import FrameType
from typing import TYPE_CHECKING

from pher_msgs_py.exit_codes import ExitCode

if TYPE_CHECKING:
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from pher_sim_node.batch_node import SimBatchNode
    from pher_sim_node.node import SimNode

LAST_DIAGNOSTICS_WAIT_S = 1.0
"""How long a dying sim waits for its last ``/diagnostics`` report to be acknowledged."""


def main(argv: list[str] | None = None) -> int:
    stop = threading.Event()

    def _on_signal(_signum: int, _frame: FrameType | None) -> None:
        stop.set()

    # Installed first, so a signal during the (slow) imports and env construction also ends cleanly.
    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    try:
        return _run(sys.argv if argv is None else argv, stop)
    except KeyboardInterrupt:
        return ExitCode.OK


@dataclass
class _Running:
    """A sim node and what runs it; the executor and threads are started by :func:`_serve`."""

    sim: SimNode | SimBatchNode
    executor: SingleThreadedExecutor | None = None
    threads: list[threading.Thread] = field(default_factory=list)


def _run(argv: list[str], stop: threading.Event) -> int:
    from pher_msgs_py.node_lifecycle import run_node
    from pher_msgs_py.ros_env import ensure_ros_isolation

    ensure_ros_isolation()
    # Offscreen camera rendering: EGL (headless GPU or Mesa) unless the user chose a backend.
    os.environ.setdefault("MUJOCO_GL", "egl")
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from pher_sim_node.envs import UnsupportedEnvError
    from pher_sim_node.node import create_sim_node

    context = rclpy.context.Context()
    rclpy.init(args=argv, context=context, signal_handler_options=SignalHandlerOptions.NO)

    def describe(error: BaseException) -> str:
        bad = isinstance(error, rclpy.exceptions.ParameterException)
        return f"bad parameter: {error}" if bad else str(error)

    # A sim keeps no state: once stopped, only the ROS teardown is left, and it must not hang the stop.
    return run_node(
        "pher_sim_node", lambda: _Running(create_sim_node(context=context)), functools.partial(_serve, stop=stop, context=context),
        config_errors=(UnsupportedEnvError, ValueError, TypeError, rclpy.exceptions.ParameterException),
        destroy=_destroy, shutdown=context.try_shutdown, interrupts=(), describe=describe,
    )  # fmt: skip


def _serve(running: _Running, stop: threading.Event, context: Context) -> int:
    """Spin and run the lockstep until a signal (OK) or a dead worker thread (FAILURE)."""
    from rclpy.executors import SingleThreadedExecutor

    from pher_msgs_py.node_lifecycle import spin_executor, watch_threads

    if stop.is_set():
        return ExitCode.OK
    sim = running.sim
    failures: list[BaseException] = []
    running.executor = SingleThreadedExecutor(context=context)
    running.executor.add_node(sim.node)
    running.threads = [
        threading.Thread(target=spin_executor, args=(running.executor,), name="executor", daemon=True),
        threading.Thread(target=_lockstep, args=(sim, failures), name="lockstep", daemon=True),
    ]
    if watch_threads(running.threads, stop, 0.5):
        return ExitCode.OK
    reason = f": {failures[0]}" if failures else ""
    try:  # the counters since the last periodic report (e.g. the env failure before a failed reset)
        sim.publish_diagnostics(wait_acked_s=LAST_DIAGNOSTICS_WAIT_S)
    except Exception as error:  # the exit line and code matter more than the report
        print(f"pher_sim_node: could not publish the last diagnostics: {error}", file=sys.stderr)
    print(f"pher_sim_node: error: a worker thread died{reason}", file=sys.stderr)
    return ExitCode.FAILURE


def _destroy(running: _Running) -> None:
    from pher_msgs_py.node_lifecycle import stop_threads

    running.sim.stop()
    stop_threads(running.executor, running.threads)
    running.sim.destroy()


def _lockstep(sim: SimNode | SimBatchNode, failures: list[BaseException]) -> None:
    """The lockstep thread: ``sim.run()``; an exception that ends it is kept for the exit line, then re-raised."""
    try:
        sim.run()
    except BaseException as error:
        failures.append(error)
        raise


if __name__ == "__main__":
    sys.exit(main())
