"""Work handed from a sim node's executor thread to its lockstep thread, which alone touches the envs.

The executor thread serves the reset service and parameter changes; it queues each as a :class:`Request`
and wakes the lockstep thread's wait (``wake``), which runs it between two env steps (:meth:`serve`). A
service callback may wait for the result (``wait_s``). Both sim nodes use it.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

from std_srvs.srv import Trigger

from pher_sim_node.outcomes import EnvResetError


@dataclass
class Request:
    """One piece of work and its outcome."""

    action: Callable[[], str]
    done: threading.Event = field(default_factory=threading.Event)
    result: str = ""
    error: str = ""

    def answer(self, response: Trigger.Response) -> Trigger.Response:
        """Fill a ``std_srvs/Trigger`` response: success and the result, or the error (or a timeout)."""
        response.success = self.done.is_set() and not self.error
        response.message = self.result if response.success else (self.error or "timed out")
        return response


class RequestQueue:
    """Thread-safe ``submit`` (any thread) and ``serve`` (the lockstep thread)."""

    def __init__(self, wake: Callable[[], None]) -> None:
        self._queue: queue.SimpleQueue[Request] = queue.SimpleQueue()
        self._wake = wake

    def submit(self, action: Callable[[], str], wait_s: float = 0.0) -> Request:
        """Queue ``action``, wake the lockstep thread, and wait up to ``wait_s`` for it to run."""
        request = Request(action)
        self._queue.put(request)
        self._wake()
        if wait_s > 0:
            request.done.wait(wait_s)
        return request

    def serve(self) -> bool:
        """Run every queued request; True if any ran.

        An exception becomes the request's error, never the loop's, except :class:`EnvResetError` (a reset that the
        env could not do): the request is answered with it, and it is raised on, since the sim cannot go on.
        """
        served = False
        while True:
            try:
                request = self._queue.get_nowait()
            except queue.Empty:
                return served
            try:
                request.result = request.action()
            except EnvResetError as error:
                request.error = f"{type(error).__name__}: {error}"
                request.done.set()
                raise
            except Exception as error:  # a request must never kill the loop
                request.error = f"{type(error).__name__}: {error}"
            request.done.set()
            served = True
