"""The teardown watchdog, in real child processes: it must end a process stuck in native code holding the GIL
(the shape of the Fast DDS teardown deadlock), with the intended exit code and a stack dump, and must not
touch a process that finishes in time."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from pher_msgs_py.teardown import DUMP_LEAD_S, arm_teardown_watchdog

# libc sleep through ctypes.PyDLL keeps the GIL for the whole call, as rclpy does inside rcl_node_fini
STUCK_HOLDING_THE_GIL = (
    "import ctypes, sys\n"
    "from pher_msgs_py.teardown import arm_teardown_watchdog\n"
    "def stuck_in_native_teardown():\n"
    "    while True:\n"
    "        ctypes.PyDLL(None).sleep(60)\n"
    "print('armed native', arm_teardown_watchdog(int(sys.argv[1]), timeout_s=0.5), flush=True)\n"
    "stuck_in_native_teardown()\n"
)


def run(code: str, *args: str, timeout: float = 20.0) -> tuple[subprocess.CompletedProcess[str], float]:
    start = time.monotonic()
    result = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=timeout)
    return result, time.monotonic() - start


@pytest.mark.parametrize("exit_code", [0, 3])
def test_a_process_stuck_with_the_gil_held_ends_with_its_code_and_its_stacks(exit_code: int) -> None:
    result, elapsed = run(STUCK_HOLDING_THE_GIL, str(exit_code))
    assert result.returncode == exit_code, result.stderr
    assert "armed native True" in result.stdout  # the POSIX timer, not the faulthandler fallback (status 1)
    assert 0.5 + DUMP_LEAD_S <= elapsed < 10.0
    assert "Timeout (0:00:00.500000)!" in result.stderr and "in stuck_in_native_teardown" in result.stderr


def test_a_process_that_finishes_in_time_keeps_its_own_exit_and_output() -> None:
    code = (
        "import sys\n"
        "from pher_msgs_py.teardown import arm_teardown_watchdog\n"
        "arm_teardown_watchdog(0, timeout_s=3.0)\n"
        "print('teardown done')\n"  # buffered: a normal exit still flushes it
        "sys.exit(4)\n"
    )
    result, _ = run(code)
    assert result.returncode == 4 and result.stdout == "teardown done\n"  # a fired watchdog would say 0
    assert "Timeout" not in result.stderr


def test_rearming_replaces_the_code_and_disarming_cancels() -> None:
    code = (
        "import time, sys\n"
        "from pher_msgs_py.teardown import arm_teardown_watchdog, disarm_teardown_watchdog\n"
        "arm_teardown_watchdog(7, timeout_s=0.3)\n"
        "arm_teardown_watchdog(5, timeout_s=0.4)\n"
        "time.sleep(1.5)\n"
        "sys.exit(9)\n"
    )
    result, _ = run(code)
    assert result.returncode == 5, result.stderr
    cancelled = code.replace("time.sleep(1.5)", "disarm_teardown_watchdog(); time.sleep(1.5)")
    result, _ = run(cancelled)
    assert result.returncode == 9 and "Timeout" not in result.stderr


@pytest.mark.parametrize(("exit_code", "timeout_s"), [(0, 0.0), (0, -1.0), (256, 1.0), (-1, 1.0)])
def test_bad_arguments_are_refused(exit_code: int, timeout_s: float) -> None:
    with pytest.raises(ValueError):
        arm_teardown_watchdog(exit_code, timeout_s=timeout_s)
