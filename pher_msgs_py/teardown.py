"""A native watchdog that bounds a node's ROS teardown, so a stop never hangs on a middleware deadlock.

Why it exists. The sim, policy, learner and recorder processes finish their own work on SIGINT (the
learner writes its checkpoint, the recorder closes its bag) and then tear down their ROS entities:
``destroy_node`` and the context shutdown, then the Fast DDS participant at interpreter exit. In about 1 of
200 stack stops (on 2-core AVX-512 hosts and on CI runners), a sim never comes back from
``Node.destroy_node`` (Fast DDS 2.14.5, the Jazzy wheels) until run_stack's stop timeout kills it (stop
exit code -9). rclpy holds
the GIL inside that native call, so no Python timer or thread can rescue the process: the rescue has to
be native too.

What it does. :func:`arm_teardown_watchdog` is called once the process's own work is done and flushed:

* after ``timeout_s``, faulthandler's C thread writes every Python thread's stack to stderr (the node's
  log then ends with ``Timeout (0:00:05)!`` and the stacks; faulthandler needs no GIL);
* ``DUMP_LEAD_S`` later, a POSIX timer (``timer_create`` with ``SIGEV_THREAD``) calls ``_exit(exit_code)``
  from a thread of the C library, GIL or not.

A teardown that finishes in time exits normally, and the timer dies with the process. What an abandoned
teardown skips is only the freeing of DDS entities: the kernel reclaims the sockets and memory, the
peers drop this participant when its lease expires, and Fast DDS's shared-memory files stay in
``/dev/shm`` as after a SIGKILL. ``exit_code`` is the code the process meant to exit with anyway (0 after
SIGINT), because the work the code stands for is complete.

Where ``timer_create`` is missing (not Linux or another libc), faulthandler itself ends the process
(exit status 1) after writing the stacks.
"""

from __future__ import annotations

import ctypes
import faulthandler
import sys

DEFAULT_TIMEOUT_S = 5.0
"""Well inside run_stack's 10 s stop timeout; a normal teardown plus interpreter exit takes ~0.1-1.5 s on 2 cores."""
DUMP_LEAD_S = 0.5
"""Seconds between the stack dump and ``_exit``, for the dump to reach the log."""

_SIGEV_THREAD = 2
_CLOCK_MONOTONIC = 1


class _SigEvent(ctypes.Structure):
    """``struct sigevent`` (glibc, 64-bit): value, signo, notify, then the SIGEV_THREAD function and attributes."""

    _fields_ = [
        ("sigev_value", ctypes.c_void_p),
        ("sigev_signo", ctypes.c_int),
        ("sigev_notify", ctypes.c_int),
        ("sigev_notify_function", ctypes.c_void_p),
        ("sigev_notify_attributes", ctypes.c_void_p),
        ("_padding", ctypes.c_int * 8),
    ]


class _TimeSpec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class _ITimerSpec(ctypes.Structure):
    _fields_ = [("it_interval", _TimeSpec), ("it_value", _TimeSpec)]


_armed: ctypes.c_void_p | None = None


def arm_teardown_watchdog(exit_code: int, timeout_s: float = DEFAULT_TIMEOUT_S) -> bool:
    """End the process with ``exit_code`` if it is still alive ``timeout_s + DUMP_LEAD_S`` seconds from now.

    Call it once the process's work is done and its files are flushed, right before the ROS teardown.
    Stdout and stderr are flushed here, as ``_exit`` flushes nothing. Calling it again re-arms it with the
    new code and timeout. Returns False where only the faulthandler fallback (exit status 1) is in place.
    """
    if timeout_s <= 0:
        raise ValueError(f"timeout_s must be > 0, got {timeout_s}")
    if not 0 <= exit_code <= 255:
        raise ValueError(f"exit_code must be in 0..255, got {exit_code}")
    for stream in (sys.stdout, sys.stderr):
        if stream is not None:
            stream.flush()
    native = _arm_exit_timer(exit_code, timeout_s + DUMP_LEAD_S)
    faulthandler.dump_traceback_later(timeout_s, repeat=False, exit=not native)
    return native


def disarm_teardown_watchdog() -> None:
    """Cancel an armed watchdog (for a process that goes on after a teardown, e.g. in tests)."""
    global _armed
    faulthandler.cancel_dump_traceback_later()
    if _armed is not None:
        _libc().timer_delete(_armed)
        _armed = None


def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(None, use_errno=True)


def _arm_exit_timer(exit_code: int, after_s: float) -> bool:
    """A one-shot POSIX timer whose expiry runs ``_exit(exit_code)`` in a new C-library thread."""
    global _armed
    try:
        libc = _libc()
        timer_create, timer_settime, timer_delete = libc.timer_create, libc.timer_settime, libc.timer_delete
        exit_function = ctypes.cast(libc._exit, ctypes.c_void_p).value
    except (AttributeError, OSError):
        return False
    if _armed is not None:
        timer_delete(_armed)
        _armed = None
    event = _SigEvent()
    event.sigev_value = exit_code or None  # union sigval: _exit reads its int argument from it
    event.sigev_notify = _SIGEV_THREAD
    event.sigev_notify_function = exit_function
    timer = ctypes.c_void_p()
    if timer_create(_CLOCK_MONOTONIC, ctypes.byref(event), ctypes.byref(timer)) != 0:
        return False
    seconds = int(after_s)
    expiry = _ITimerSpec(_TimeSpec(0, 0), _TimeSpec(seconds, int((after_s - seconds) * 1e9)))
    if timer_settime(timer, 0, ctypes.byref(expiry), None) != 0:
        timer_delete(timer)
        return False
    _armed = timer
    return True
