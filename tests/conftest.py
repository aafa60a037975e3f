"""Test-wide ROS 2 isolation and the real-process harness fixtures.

Every test process (the main one and each pytest-xdist worker) gets, before anything imports rclpy:

- ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (DDS discovery never leaves loopback), and
- its own ``ROS_DOMAIN_ID`` in 1..101, reserved with an exclusive ``flock`` on a file under the system temp
  dir, so concurrent pytest runs and xdist workers on one machine never share a domain.

Child processes started by the harness inherit both.
"""

from __future__ import annotations

import os
import sys

import pytest

from tests.harness.domain import reserve_domain_id

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ["ROS_DOMAIN_ID"] = str(reserve_domain_id())
os.environ.setdefault("PYTHONUNBUFFERED", "1")
# Child nodes import the project from the checkout even without an editable install.
_root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (_root, os.environ.get("PYTHONPATH", "")) if p)
if _root not in sys.path:
    sys.path.insert(0, _root)

pytest_plugins = ["tests.harness.fixtures", "tests.trained_reach"]


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The slow (learning and end-to-end) tests are collected first, the others after them in their order.

    ``make test`` runs the whole suite in one pytest-xdist session: the few long tests start at once, one per
    worker, and the many short ones fill the workers around them, so no long test is left alone at the end
    with the other workers idle (the session lasts about its total CPU time over the cores).
    """
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
