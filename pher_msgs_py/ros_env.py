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


STATIC_PEERS_VARIABLE = "ROS_STATIC_PEERS"
DISCOVERY_SERVER_VARIABLE = "ROS_DISCOVERY_SERVER"
SUPER_CLIENT_VARIABLE = "ROS_SUPER_CLIENT"


class Discovery(Enum):
    """DDS discovery range (the values of ``ROS_AUTOMATIC_DISCOVERY_RANGE``)."""

    LOCALHOST = "LOCALHOST"
    SUBNET = "SUBNET"


class DiscoveryMode(Enum):
    """How run_stack's nodes find each other (``--discovery``); see :func:`discovery_environment`."""

    LOCALHOST = "localhost"
    """This host only (loopback); the default."""
    SUBNET = "subnet"
    """Multicast on the LAN (SPDP); every host of the run on one multicast-capable subnet."""
    STATIC = "static"
    """No multicast: this host plus unicast to ``ROS_STATIC_PEERS`` (the other hosts' addresses)."""
    SERVER = "server"
    """No multicast: every participant is a client of a Fast DDS discovery server (``ROS_DISCOVERY_SERVER``)."""


def discovery_environment(mode: DiscoveryMode, peers: str | None = None, server: str | None = None) -> dict[str, str]:
    """The variables that select ``mode`` for every node of a run.

    - localhost / subnet: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` / ``SUBNET``.
    - static: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (this host's nodes, no multicast) and
      ``ROS_STATIC_PEERS=ip;ip`` (Jazzy: unicast discovery of the nodes on those hosts).
    - server: ``ROS_DISCOVERY_SERVER=ip:port`` (Fast DDS makes each participant a client of that server),
      ``ROS_SUPER_CLIENT=TRUE`` (a client otherwise learns only the topics it matches, and the learner and
      policy find their sims by listing ``/pher/*/spec``), and the range left to Fast DDS (``SYSTEM_DEFAULT``).
    """
    if mode is DiscoveryMode.STATIC:
        if not peers:
            raise ValueError("--discovery static needs --peers IP[;IP...] (the run's other hosts)")
        return {DISCOVERY_VARIABLE: Discovery.LOCALHOST.value, STATIC_PEERS_VARIABLE: peers.replace(",", ";")}
    if mode is DiscoveryMode.SERVER:
        if not server:
            raise ValueError("--discovery server needs --discovery-server IP:PORT (see scripts/discovery_server.py)")
        return {DISCOVERY_VARIABLE: "SYSTEM_DEFAULT", DISCOVERY_SERVER_VARIABLE: server, SUPER_CLIENT_VARIABLE: "TRUE"}
    if peers or server:
        raise ValueError("--peers goes with --discovery static, --discovery-server with --discovery server")
    return {DISCOVERY_VARIABLE: Discovery[mode.name].value}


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
