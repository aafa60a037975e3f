"""``pher-record DIR``: record the stack's topics, raw CDR, into split rosbag2 (MCAP, Jazzy) bags.

Default topics (discovered as they appear, every ``--discovery-period`` seconds)::

    /pher/*/step  /pher/*/joint_command  /pher/*/joint_states  /pher/*/goal  /pher/*/spec
    /pher/learner/stats  /pher/policy/stats

Positional ``TOPIC`` patterns replace that list (``*`` matches within one name segment). Each topic is
subscribed with ``raw=True`` and a QoS matching its publishers (transient_local for latched specs and
goals, best effort for sensor data), and every message is written with its receive time into
``DIR/split_NNNN/`` (see :mod:`pher_msgs_py.bag.recorder` for splitting). SIGINT or SIGTERM first writes what
DDS has already delivered (until 0.3 s pass without a message, 5 s at most), then closes the open split
and exits 0. To drive it from another program, run it as a process
(``python -m pher_msgs_py.tools.record DIR ...``, stop it with SIGINT) or use :class:`Recorder` on your node.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from fnmatch import fnmatchcase
from pathlib import Path
from typing import Any

from rclpy.node import Node

from pher_msgs_py.bag import BagError, BagRecorderCore, SplitPolicy
from pher_msgs_py.bag.cdr import import_message_class
from pher_msgs_py.bag.recorder import SplitState
from pher_msgs_py.teardown import arm_teardown_watchdog
from pher_msgs_py.tools.graph import matching_qos, to_rosbags_qos, tool_node
from pher_msgs_py.topics import LEARNER_STATS_TOPIC, NAMESPACE, POLICY_STATS_TOPIC

DEFAULT_TOPICS = (
    f"{NAMESPACE}/*/step",
    f"{NAMESPACE}/*/joint_command",
    f"{NAMESPACE}/*/joint_states",
    f"{NAMESPACE}/*/goal",
    f"{NAMESPACE}/*/spec",
    LEARNER_STATS_TOPIC,
    POLICY_STATS_TOPIC,
)
SUBSCRIPTION_DEPTH = 1000


def topic_matches(topic: str, patterns: Sequence[str]) -> bool:
    """Segment-wise glob: ``/pher/*/step`` matches ``/pher/a/step`` but not ``/pher/a/b/step``."""
    parts = topic.split("/")
    return any(
        len(pattern.split("/")) == len(parts)
        and all(fnmatchcase(part, glob) for part, glob in zip(parts, pattern.split("/"), strict=True))
        for pattern in patterns
    )


def _log(text: str) -> None:
    print(f"[pher-record] {text}", file=sys.stderr, flush=True)


class Recorder:
    """Discovers matching topics on ``node`` and feeds their raw messages into ``core``."""

    def __init__(self, node: Node, core: BagRecorderCore, patterns: Sequence[str], discovery_period: float) -> None:
        self.node = node
        self.core = core
        self.patterns = list(patterns)
        self._subscribed: set[str] = set()
        self._skipped: set[str] = set()
        self._receiving: set[str] = set()
        self._subscriptions: list[Any] = []
        self.discover()
        self._timer = node.create_timer(discovery_period, self.discover)

    def discover(self) -> None:
        for topic, types in self.node.get_topic_names_and_types():
            if topic in self._subscribed or topic in self._skipped or not topic_matches(topic, self.patterns):
                continue
            if len(types) != 1:
                _log(f"skipping {topic}: several types {types}")
                self._skipped.add(topic)
                continue
            publishers = self.node.get_publishers_info_by_topic(topic)
            if not publishers:
                continue  # wait until a publisher shows its QoS (e.g. transient_local for latched topics)
            msgtype = types[0]
            try:
                message_class = import_message_class(msgtype)
            except (ImportError, ValueError) as error:
                _log(f"skipping {topic}: cannot import {msgtype}: {error}")
                self._skipped.add(topic)
                continue
            qos = matching_qos(publishers, depth=SUBSCRIPTION_DEPTH)
            offered = [to_rosbags_qos(publishers[0].qos_profile)]

            def callback(raw: bytes, topic: str = topic, msgtype: str = msgtype, offered: Any = offered) -> None:
                self.core.write(topic, msgtype, raw, time.time_ns(), offered)
                if topic not in self._receiving:
                    self._receiving.add(topic)
                    _log(f"first message on {topic}")

            self._subscriptions.append(self.node.create_subscription(message_class, topic, callback, qos, raw=True))
            self._subscribed.add(topic)
            _log(f"recording {topic} [{msgtype}] ({qos.reliability.name}, {qos.durability.name})")


def _drain(executor: Any, core: BagRecorderCore, quiet_s: float = 0.3, limit_s: float = 5.0) -> None:
    """On stop, write what DDS has already delivered: spin until nothing arrived for ``quiet_s`` (at most ``limit_s``)."""
    end = time.monotonic() + limit_s
    last_count = -1
    quiet_since = time.monotonic()
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.02)
        count = sum(core.counters.messages.values())
        if count != last_count:
            last_count, quiet_since = count, time.monotonic()
        elif time.monotonic() - quiet_since >= quiet_s:
            return


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pher-record", description=__doc__.split("\n")[0])
    parser.add_argument("directory", type=Path, help="output directory (created; must be empty unless --append)")
    parser.add_argument("topics", nargs="*", help=f"topic patterns (default: {' '.join(DEFAULT_TOPICS)})")
    parser.add_argument(
        "--append", action="store_true", help="continue after the splits already in DIR (e.g. a respawned recorder)"
    )
    parser.add_argument("--split-episodes", type=int, default=None, help="close a split every N episodes")
    parser.add_argument("--split-mb", type=float, default=None, help="close a split once it holds M MB of messages")
    parser.add_argument("--discovery-period", type=float, default=0.5, help="seconds between topic discoveries")
    parser.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        policy = SplitPolicy(
            max_episodes=args.split_episodes,
            max_bytes=None if args.split_mb is None else max(1, int(args.split_mb * 1_000_000)),
        )

        def closed(split: SplitState) -> None:
            _log(f"closed {split.path.name}: {sum(split.messages.values())} messages, {split.episode_count} episodes")

        core = BagRecorderCore(args.directory, policy, on_split_closed=closed, append=args.append)
    except (BagError, ValueError) as error:
        print(f"pher-record: error: {error}", file=sys.stderr)
        return 1
    try:
        with tool_node("pher_recorder") as (node, executor, stop):
            Recorder(node, core, args.topics or DEFAULT_TOPICS, args.discovery_period)
            deadline = None if args.duration is None else time.monotonic() + args.duration
            while not stop.requested and (deadline is None or time.monotonic() < deadline):
                executor.spin_once(timeout_sec=0.1)
            _drain(executor, core)
            core.close()
            counters = core.counters
            _log(
                f"stopped: {sum(counters.messages.values())} messages in {counters.splits_closed} split(s) under "
                f"{args.directory}; per topic {counters.messages}; episodes {counters.episodes}"
                + (f"; re-encoded for rosbags {counters.reencoded}" if counters.reencoded else "")
            )
            arm_teardown_watchdog(0)  # the bag is closed: only the ROS teardown is left, and it must not hang
    finally:
        core.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
