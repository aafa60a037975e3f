"""pytest fixtures: an rclpy node in its own context, and a node-process launcher that always cleans up."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import pytest

from tests.harness.processes import NodeProcess, release_executor

_counter = itertools.count()


@pytest.fixture
def ros_node() -> Iterator[object]:
    """An rclpy ``Node`` in a private context (init'ed and shut down around the test)."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node(f"pher_test_client_{next(_counter)}", context=context)
    try:
        yield node
    finally:
        release_executor(node)
        node.destroy_node()
        context.try_shutdown()


@pytest.fixture
def spawn(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[Callable[..., NodeProcess]]:
    """``spawn(args, name)`` starts a real process; every one is stopped by pid at teardown, pass or fail."""
    started: list[NodeProcess] = []

    def _spawn(args: Sequence[str], name: str, env: dict[str, str] | None = None) -> NodeProcess:
        process = NodeProcess(args, name, tmp_path, env=env)
        started.append(process)
        return process

    yield _spawn
    failed = getattr(request.node, "rep_call", None)
    for process in reversed(started):
        process.stop()
        if failed is not None and failed.failed:
            print(f"\n--- log of {process.name} (pid {process.pid}, rc {process.returncode})\n{process.log()[-4000:]}")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Iterator[None]:
    outcome = yield
    report = outcome.get_result()  # type: ignore[attr-defined]
    if report.when == "call":
        item.rep_call = report  # type: ignore[attr-defined]
