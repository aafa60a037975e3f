"""Entry point: ``python -m pher_sim_node --ros-args -p env_id:=FetchPush-v4 ...`` (console script ``pher-sim-node``).

Exit codes: 0 after SIGINT/SIGTERM (within 2 s, no traceback); 2 for a bad parameter or an unsupported env id
(one line on stderr naming the problem and, for env ids, listing the supported ones); 1 if a worker thread
died, for example on :class:`~pher_sim_node.outcomes.EnvResetError` (an env that cannot reset; after the thread's
traceback, a last stderr line names it), which a supervisor answers with a respawn. Before it ends so, the process
publishes its ``/diagnostics`` once more, so that the counters since the last periodic report (the env failure
that preceded a failed reset, say) reach the supervisor. The ROS teardown runs
under :func:`pher_msgs_py.teardown.arm_teardown_watchdog`: should it hang in the middleware, the process
still ends with its exit code after 5 s, its log ending with every thread's stack.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from types import FrameType
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from pher_sim_node.batch_node import SimBatchNode
    from pher_sim_node.node import SimNode

EXIT_OK = 0
EXIT_BAD_PARAMETER = 2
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
        return EXIT_OK


def _run(argv: list[str], stop: threading.Event) -> int:
    from pher_msgs_py.ros_env import ensure_ros_isolation
    from pher_msgs_py.teardown import arm_teardown_watchdog

    ensure_ros_isolation()
    # Offscreen camera rendering: EGL (headless GPU or Mesa) unless the user chose a backend.
    os.environ.setdefault("MUJOCO_GL", "egl")
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from pher_sim_node.envs import UnsupportedEnvError
    from pher_sim_node.node import create_sim_node, spin_executor

    context = rclpy.context.Context()
    rclpy.init(args=argv, context=context, signal_handler_options=SignalHandlerOptions.NO)
    sim = None
    executor: SingleThreadedExecutor | None = None
    threads: list[threading.Thread] = []
    failures: list[BaseException] = []
    code = 1  # the interpreter's status for an exception escaping from here
    try:
        try:
            sim = create_sim_node(context=context)
        except (UnsupportedEnvError, ValueError, TypeError) as error:
            print(f"pher_sim_node: error: {error}", file=sys.stderr)
            code = EXIT_BAD_PARAMETER
            return code
        except rclpy.exceptions.ParameterException as error:
            print(f"pher_sim_node: error: bad parameter: {error}", file=sys.stderr)
            code = EXIT_BAD_PARAMETER
            return code
        if stop.is_set():
            code = EXIT_OK
            return code
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(sim.node)
        threads = [
            threading.Thread(target=spin_executor, args=(sim.node, executor), name="executor", daemon=True),
            threading.Thread(target=_lockstep, args=(sim, failures), name="lockstep", daemon=True),
        ]
        for thread in threads:
            thread.start()
        while not stop.wait(0.5):
            if not all(thread.is_alive() for thread in threads):
                reason = f": {failures[0]}" if failures else ""
                try:  # the counters since the last periodic report (e.g. the env failure before a failed reset)
                    sim.publish_diagnostics(wait_acked_s=LAST_DIAGNOSTICS_WAIT_S)
                except Exception as error:  # the exit line and code matter more than the report
                    print(f"pher_sim_node: could not publish the last diagnostics: {error}", file=sys.stderr)
                print(f"pher_sim_node: error: a worker thread died{reason}", file=sys.stderr)
                code = 1
                return code
        code = EXIT_OK
        return code
    finally:
        # A sim keeps no state: once stopped, only the ROS teardown is left, and it must not hang the stop.
        arm_teardown_watchdog(code)
        if sim is not None:
            sim.stop()
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        for thread in threads:
            thread.join(timeout=1.0)
        if sim is not None:
            sim.destroy()
        context.try_shutdown()


def _lockstep(sim: SimNode | SimBatchNode, failures: list[BaseException]) -> None:
    """The lockstep thread: ``sim.run()``; an exception that ends it is kept for the exit line, then re-raised."""
    try:
        sim.run()
    except BaseException as error:
        failures.append(error)
        raise


if __name__ == "__main__":
    sys.exit(main())
