"""Network isolation of every ROS 2 process this project starts.

Hard rule of this project: DDS discovery stays on loopback unless a user explicitly opts out. Call
:func:`ensure_ros_isolation` before ``rclpy.init()`` in every entry point. It sets
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless the variable is already set (the explicit opt-out is
to set it yourself, e.g. ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``, or ``run_stack.py --discovery subnet``).
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping
from enum import Enum

DISCOVERY_VARIABLE = "ROS_AUTOMATIC_DISCOVERY_RANGE"
DOMAIN_VARIABLE = "ROS_DOMAIN_ID"
MAX_DOMAIN_ID = 101


class Discovery(Enum):
    """DDS discovery range (the values of ``ROS_AUTOMATIC_DISCOVERY_RANGE``)."""

    LOCALHOST = "LOCALHOST"
    SUBNET = "SUBNET"


def ensure_ros_isolation(environ: MutableMapping[str, str] | None = None) -> str:
    """Default discovery to LOCALHOST (keeping an explicit user choice) and check the domain id.

    Returns the discovery range in force. Raises ``ValueError`` for a domain id outside 0..101.
    """
    env = os.environ if environ is None else environ
    env.setdefault(DISCOVERY_VARIABLE, Discovery.LOCALHOST.value)
    domain = env.get(DOMAIN_VARIABLE)
    if domain and (not domain.isdigit() or not 0 <= int(domain) <= MAX_DOMAIN_ID):
        raise ValueError(f"{DOMAIN_VARIABLE}={domain!r} must be an integer in 0..{MAX_DOMAIN_ID}")
    return env[DISCOVERY_VARIABLE]


def child_environment(discovery: Discovery, base: MutableMapping[str, str] | None = None) -> dict[str, str]:
    """The environment for a child process, with the discovery range set explicitly."""
    env = dict(os.environ if base is None else base)
    env[DISCOVERY_VARIABLE] = discovery.value
    ensure_ros_isolation(env)
    return env
