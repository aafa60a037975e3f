"""scripts/bench_sim.py's DDS round-trip floor against a real echo process."""

from __future__ import annotations

import importlib.util
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]


def load_bench_sim():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("bench_sim", ROOT / "scripts" / "bench_sim.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def context() -> Iterator[Any]:
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    yield context
    context.try_shutdown()


@pytest.mark.dds
@pytest.mark.timeout(120)
def test_round_trips_back_to_back_each_get_replies_and_the_second_includes_the_echos_work(context: Any) -> None:
    """round_trip_s pings until a reply comes back and only then times, so back-to-back round trips
    each get replies. Its own endpoint counts can be non-zero before the echo side has matched, and a
    single first ping would then be lost ("no reply from the echo process" on the second env).

    The second is ``--wakeup``'s: a round trip includes the echo's busy work, and polling before blocking loses
    no reply."""
    bench_sim = load_bench_sim()
    seconds = bench_sim.round_trip_s(context, bench_sim.STEP_SIZED_PAYLOAD, count=50)
    assert math.isfinite(seconds) and 0.0 < seconds < 0.05
    seconds = bench_sim.round_trip_s(context, bench_sim.STEP_SIZED_PAYLOAD, count=50, work_ms=2.0, spin_s=0.0005)
    assert math.isfinite(seconds) and 0.002 <= seconds < 0.05
