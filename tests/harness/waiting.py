"""Wait for an event, never for a time: poll a predicate until it holds, and fail naming what did not happen.

Every test waits through :func:`wait_for` (poll, sleeping between polls) or :func:`spin_until` (poll, spinning a
ROS node between polls so that its callbacks run). A timeout is only the bound on how long the event may take;
passing it raises :class:`WaitTimeoutError`, whose message names the event, the bound, the predicate's last value
and, where given, what ``describe()`` says of the state at that moment (a counter, a log tail).

``processes`` are the real processes the event depends on: if one of them exits before the event, the wait
fails at once with that process's exit code and log tail instead of sitting out the timeout.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Protocol, TypeVar

if TYPE_CHECKING:
    from rclpy.node import Node

T = TypeVar("T")

POLL_INTERVAL_S = 0.02
"""Seconds between two polls of :func:`wait_for` (and the spin timeout of :func:`spin_until`)."""


class WatchedProcess(Protocol):
    """What a wait needs of a process it depends on (``tests.harness.processes.NodeProcess`` has it)."""

    name: str

    @property
    def returncode(self) -> int | None: ...

    def log(self) -> str: ...


class WaitTimeoutError(AssertionError):
    """An awaited event did not happen in time (an AssertionError, so pytest reports it as a test failure)."""


class ProcessExitedError(AssertionError):
    """A process an awaited event depends on exited before the event."""


def _describe(describe: Callable[[], object] | None) -> str:
    if describe is None:
        return ""
    try:
        return f"\n  state: {describe()}"
    except Exception as error:  # the report must not hide the timeout behind another error
        return f"\n  state: <describe() raised {error!r}>"


def _check_processes(processes: Sequence[WatchedProcess], what: str) -> None:
    for process in processes:
        code = process.returncode
        if code is not None:
            raise ProcessExitedError(f"{process.name} exited with {code} before {what}:\n{process.log()[-3000:]}")


def poll(predicate: Callable[[], T], timeout: float, step: Callable[[], None]) -> T:
    """Call ``predicate`` until it returns a truthy value or ``timeout`` seconds pass, ``step()`` between calls.

    Returns the truthy value, or the last (falsy) one if the time ran out; the predicate is always asked once
    more after the deadline, so an event that happened during the last step still counts.
    """
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value or time.monotonic() >= deadline:
            return value
        step()


def wait_for(
    predicate: Callable[[], T],
    timeout: float,
    what: str,
    *,
    describe: Callable[[], object] | None = None,
    processes: Sequence[WatchedProcess] = (),
    step: Callable[[], None] | None = None,
    interval: float = POLL_INTERVAL_S,
) -> T:
    """Poll ``predicate`` until it is truthy and return that value; raise :class:`WaitTimeoutError` naming ``what``.

    ``what`` says the event in words ("the learner's first checkpoint"). ``step`` replaces the sleep between
    polls (:func:`spin_until` spins a node there); ``interval`` is the sleep's length otherwise (longer for a
    costly predicate). ``processes``: see the module docstring.
    """
    pause = step if step is not None else (lambda: time.sleep(interval))

    def checked() -> T:
        value = predicate()
        if not value:
            _check_processes(processes, what)
        return value

    value = poll(checked if processes else predicate, timeout, pause)
    if not value:
        raise WaitTimeoutError(
            f"{what}: did not happen within {timeout:g} s (last value {value!r}){_describe(describe)}"
        )
    return value


def spin_until(
    node: Node,
    predicate: Callable[[], T],
    timeout: float,
    what: str | None = None,
    *,
    describe: Callable[[], object] | None = None,
    processes: Sequence[WatchedProcess] = (),
) -> T:
    """Spin ``node`` (its own executor) until ``predicate()`` is truthy; return the predicate's value.

    With ``what`` a timeout raises :class:`WaitTimeoutError` naming the event (the form to use); without it the last,
    falsy value is returned, for a caller that tries again (a publisher loop) or asserts with its own message.
    """
    from tests.harness.processes import executor_for

    executor = executor_for(node)

    def spin() -> None:
        executor.spin_once(timeout_sec=POLL_INTERVAL_S)  # type: ignore[attr-defined]

    if what is None:
        return poll(predicate, timeout, spin)
    return wait_for(predicate, timeout, what, describe=describe, processes=processes, step=spin)


def spin_once(node: Node, timeout: float = POLL_INTERVAL_S) -> None:
    """Run the callbacks of what has arrived for ``node``, waiting at most ``timeout`` for one: the pace of a
    publisher loop that must let its own subscriptions (stats, acknowledgements) through between messages."""
    from tests.harness.processes import executor_for

    executor_for(node).spin_once(timeout_sec=timeout)  # type: ignore[attr-defined]
