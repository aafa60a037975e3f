"""``pher-record DIR``: record the stack's topics, raw CDR, into split rosbag2 (MCAP, Jazzy) bags.

Default topics (discovered as they appear, every ``--discovery-period`` seconds)::

    /pher/*/step  /pher/*/joint_command  /pher/*/joint_states  /pher/*/goal  /pher/*/spec
    /pher/*/step_batch  /pher/*/command_batch  /pher/learner/stats  /pher/policy/stats

(``step_batch`` and ``command_batch``: the per-round messages of a sim process serving several envs, see
:mod:`pher_msgs_py.batch`.)

Positional ``TOPIC`` patterns replace that list (``*`` matches within one name segment). Each topic is
subscribed with ``raw=True`` and a QoS matching its publishers (transient_local for latched specs and
goals, best effort for sensor data), and every message is written with its receive time into
``DIR/split_NNNN/`` (see :mod:`pher_msgs_py.bag.recorder` for splitting) with its publication sequence
number. A chunk goes to disk every ``--chunk-period`` seconds (default 1) and every ``--chunk-mb`` MB (default
1), so a SIGKILL loses at most the last ``--chunk-period`` seconds (+ 0.1 s of timer slack) of messages,
and ``pher-bag reindex DIR`` recovers the rest of the killed split. Every message it never received (by
sequence gaps, :mod:`pher_msgs_py.drops`) is counted and published on /diagnostics every second; with
``--append`` (a respawned recorder) the gaps from the last message in DIR's last split count too, which
are the messages missed while no recorder ran. SIGINT or SIGTERM first writes what
DDS has already delivered (until 0.3 s pass without a message, 5 s at most), then closes the open split
and exits 0. To drive it from another program, run it as a process
(``python -m pher_msgs_py.tools.record DIR ...``, stop it with SIGINT) or use :class:`Recorder` on your node.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable, Sequence
from fnmatch import fnmatchcase
from pathlib import Path
from typing import Any, cast

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node

from pher_msgs_py.bag import BagError, BagRecorderCore, SplitPolicy
from pher_msgs_py.bag.cdr import import_message_class
from pher_msgs_py.bag.recorder import SplitState
from pher_msgs_py.bag.reindex import last_sequences
from pher_msgs_py.drops import DropCounters, SequenceGaps
from pher_msgs_py.exit_codes import ExitCode
from pher_msgs_py.teardown import arm_teardown_watchdog
from pher_msgs_py.tools.graph import matching_qos, to_rosbags_qos, tool_node
from pher_msgs_py.topics import DIAGNOSTICS_TOPIC, LEARNER_STATS_TOPIC, NAMESPACE, POLICY_STATS_TOPIC

DEFAULT_TOPICS = (
    f"{NAMESPACE}/*/step",
    f"{NAMESPACE}/*/joint_command",
    f"{NAMESPACE}/*/joint_states",
    f"{NAMESPACE}/*/goal",
    f"{NAMESPACE}/*/spec",
    f"{NAMESPACE}/*/step_batch",
    f"{NAMESPACE}/*/command_batch",
    LEARNER_STATS_TOPIC,
    POLICY_STATS_TOPIC,
)
SUBSCRIPTION_DEPTH = 1000
NODE_NAME = "pher_recorder"
TICK_PERIOD_S = 0.1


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

    def __init__(
        self,
        node: Node,
        core: BagRecorderCore,
        patterns: Sequence[str],
        discovery_period: float,
        previous_sequences: dict[str, int] | None = None,
    ) -> None:
        """``previous_sequences``: the last sequence number per topic already in the bag (a respawned recorder)."""
        self.node = node
        self.core = core
        self.patterns = list(patterns)
        self.drops = DropCounters()
        for topic, sequence in (previous_sequences or {}).items():
            self.drops.gaps[topic] = SequenceGaps(last=sequence)
        self._subscribed: set[str] = set()
        self._skipped: set[str] = set()
        self._receiving: set[str] = set()
        self._subscriptions: list[Any] = []
        self.discover()
        self._timer = node.create_timer(discovery_period, self.discover)
        self._tick_timer = node.create_timer(TICK_PERIOD_S, core.tick)
        self._diagnostics = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        self._diagnostics_timer = node.create_timer(1.0, self.publish_diagnostics)

    def publish_diagnostics(self) -> None:
        array = DiagnosticArray(status=[self.drops.status(NODE_NAME, str(os.getpid()))])
        array.header.stamp = self.node.get_clock().now().to_msg()
        self._diagnostics.publish(array)

    def _callback(self, topic: str, msgtype: str, offered: list[Any]) -> Callable[[bytes, Any], None]:
        """A two-argument callback: rclpy then passes the message info (its publication sequence number)."""

        def callback(raw: bytes, info: Any) -> None:
            self.drops.observe(topic, info)
            sequence = info.get("publication_sequence_number") if isinstance(info, dict) else None
            self.core.write(topic, msgtype, raw, time.time_ns(), offered, sequence or 0)
            if topic not in self._receiving:
                self._receiving.add(topic)
                _log(f"first message on {topic}")

        return callback

    def _lost_callback(self, topic: str) -> Callable[[Any], None]:
        return lambda event: self.drops.on_message_lost(topic, int(event.total_count_change))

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

            events = SubscriptionEventCallbacks(message_lost=self._lost_callback(topic))
            subscription = self.node.create_subscription(
                message_class, topic, cast(Any, self._callback(topic, msgtype, offered)), qos, raw=True,
                event_callbacks=events,
            )  # fmt: skip
            self._subscriptions.append(subscription)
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
    parser.add_argument(
        "--chunk-period",
        type=float,
        default=1.0,
        help="write a chunk to disk at least every S seconds (the loss bound of a kill; default 1)",
    )
    parser.add_argument("--chunk-mb", type=float, default=1.0, help="and every M MB of messages (default 1)")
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

        if not args.chunk_period > 0 or not args.chunk_mb > 0:
            raise ValueError(f"--chunk-period and --chunk-mb must be > 0, got {args.chunk_period}, {args.chunk_mb}")
        previous = last_sequences(args.directory) if args.append and args.directory.is_dir() else {}
        core = BagRecorderCore(
            args.directory, policy, on_split_closed=closed, append=args.append,
            chunk_bytes=max(1, int(args.chunk_mb * 1_000_000)), chunk_period_s=args.chunk_period,
        )  # fmt: skip
    except (BagError, ValueError) as error:
        print(f"pher-record: error: {error}", file=sys.stderr)
        return ExitCode.FAILURE
    except OSError as error:  # the folder cannot be made or written
        print(f"pher-record: error: {args.directory}: cannot create or write there ({error.strerror or error})",
              file=sys.stderr)  # fmt: skip
        return ExitCode.FAILURE
    try:
        with tool_node(NODE_NAME) as (node, executor, stop):
            recorder = Recorder(node, core, args.topics or DEFAULT_TOPICS, args.discovery_period, previous)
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
                + f"; never received {recorder.drops.dropped()}"
            )
            recorder.publish_diagnostics()
            arm_teardown_watchdog(0)  # the bag is closed: only the ROS teardown is left, and it must not hang
    finally:
        core.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
