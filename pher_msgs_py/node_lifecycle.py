"""The one life cycle of a node process's ``main``: build the node, run it, then tear ROS down under the watchdog.

    code = FAILURE                          the interpreter's status for an exception escaping from here
    node = make()                           a config error: one line "<program>: error: ...", CONFIG_ERROR
    code = run(node)                        an interrupt (Ctrl-C, an external rclpy shutdown): OK
    finally: finish(node)                   work that must end before the teardown (the learner's checkpoint)
             arm_teardown_watchdog(code)    from here only the ROS teardown is left, and it must not hang
             destroy(node); shutdown()

The learner, policy and sim nodes' ``main`` are this with their own ``make`` / ``run`` / ``finish``; each does its
process set-up (signal handlers, ``rclpy.init``) before. See :mod:`pher_msgs_py.teardown` for the watchdog.
"""

from __future__ import annotations

import contextlib
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from rclpy.executors import ExternalShutdownException

from pher_msgs_py.exit_codes import ExitCode
from pher_msgs_py.teardown import arm_teardown_watchdog

NodeT = TypeVar("NodeT")
INTERRUPTS: tuple[type[BaseException], ...] = (KeyboardInterrupt, ExternalShutdownException)
"""What ends a node with :attr:`ExitCode.OK` while it runs."""


def run_node(
    program: str,
    make: Callable[[], NodeT],
    run: Callable[[NodeT], int],
    *,
    config_errors: tuple[type[BaseException], ...],
    destroy: Callable[[NodeT], None],
    shutdown: Callable[[], object],
    finish: Callable[[NodeT], None] | None = None,
    interrupts: tuple[type[BaseException], ...] = INTERRUPTS,
    describe: Callable[[BaseException], str] = str,
) -> int:
    """The exit code of one node process (see the module docstring).

    ``describe(error)`` is the text after ``"<program>: error: "`` for a config error from ``make``.
    """
    node: NodeT | None = None
    code: int = ExitCode.FAILURE
    try:
        try:
            node = make()
        except config_errors as error:  # a respawn would fail the same way
            print(f"{program}: error: {describe(error)}", file=sys.stderr)
            code = ExitCode.CONFIG_ERROR
            return code
        code = run(node)
        return code
    except interrupts:
        code = ExitCode.OK
        return code
    finally:
        if node is not None and finish is not None:
            finish(node)
        arm_teardown_watchdog(code)
        if node is not None:
            destroy(node)
        shutdown()


def spin_executor(executor: Any) -> None:
    """An executor thread's body: ``executor.spin()`` until shutdown, swallowing the shutdown exceptions."""
    with contextlib.suppress(ExternalShutdownException, KeyboardInterrupt):
        executor.spin()


def watch_threads(threads: Sequence[threading.Thread], stop: threading.Event, period_s: float) -> bool:
    """Start ``threads`` and wait: True once ``stop`` is set, False as soon as one of them has ended (checked every
    ``period_s``)."""
    for thread in threads:
        thread.start()
    while not stop.wait(period_s):
        if not all(thread.is_alive() for thread in threads):
            return False
    return True


def stop_threads(executor: Any, threads: Sequence[threading.Thread], timeout_s: float = 1.0) -> None:
    """Shut the executor down (if one was made) and join ``threads``, each wait bounded by ``timeout_s``."""
    if executor is not None:
        executor.shutdown(timeout_sec=timeout_s)
    for thread in threads:
        thread.join(timeout=timeout_s)
