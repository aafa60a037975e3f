"""``pher-topic``: ``list``, ``echo``, ``hz`` and ``info`` on rclpy, in the manner of ``ros2 topic``; ``shm-clean``.

Examples::

    pher-topic list -t
    pher-topic echo /pher/fetch_reach_0/step --once --decode
    pher-topic echo /pher/fetch_reach_0/step --decode --field observation -n 5
    pher-topic echo /pher/fetch_reach_0/joint_states --no-arr
    pher-topic hz /pher/fetch_reach_0/step --timeout 5
    pher-topic info /pher/fetch_reach_0/spec
    pher-topic shm-clean --dry-run        # Fast DDS files in /dev/shm whose owner is dead (fastdds shm clean)

Echo subscribes with a QoS that matches the discovered publishers (reliable only if all are,
transient_local only if all are, so latched specs and goals are received by a late echo).
An unknown topic or a type that cannot be imported is one line on stderr and exit status 1;
``--timeout`` with no message received is exit status 2.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from collections import deque
from pathlib import Path
from typing import Any

from rclpy.node import Node
from rclpy.serialization import deserialize_message

from pher_msgs_py.bag.cdr import import_message_class
from pher_msgs_py.tools import introspection
from pher_msgs_py.tools.graph import (
    Stop,
    ToolError,
    describe_qos,
    matching_qos,
    spin_for,
    tool_node,
    topic_types,
    wait_for_topic,
)

EXIT_ERROR = 1
EXIT_NO_MESSAGE = 2


def _import_type(msgtype: str, topic: str) -> Any:
    try:
        return import_message_class(msgtype)
    except (ImportError, ValueError) as error:
        raise ToolError(f"cannot import message type {msgtype!r} of topic {topic}: {error}") from None


def _resolve(node: Node, executor: Any, stop: Stop, args: argparse.Namespace) -> tuple[str, Any]:
    msgtype = args.type or wait_for_topic(node, executor, args.topic, args.wait, stop)
    return msgtype, _import_type(msgtype, args.topic)


def cmd_list(args: argparse.Namespace) -> int:
    with tool_node("pher_topic_list") as (node, executor, stop):
        # discovery has no "done": wait --wait seconds, longer (up to twice) while topics keep appearing
        spin_for(executor, args.wait, stop)
        known = set(topic_types(node))
        for _ in range(max(1, int(args.wait / 0.5))):
            spin_for(executor, 0.5, stop)
            now = set(topic_types(node))
            if now == known:
                break
            known = now
        for name, types in sorted(topic_types(node).items()):
            print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def _render(message: Any, msgtype: str, args: argparse.Namespace) -> str:
    plain: Any = None
    if args.decode:
        plain = introspection.decode_record(message, msgtype)
    if plain is None:
        plain = introspection.to_plain(message, no_arr=args.no_arr)
    if args.field:
        try:
            plain = introspection.select_field(plain, args.field, msgtype)
        except KeyError as error:
            raise ToolError(str(error.args[0])) from None
    if args.csv:
        return ",".join(introspection.flatten(plain))
    return introspection.dump_yaml(plain) + "---"


def cmd_echo(args: argparse.Namespace) -> int:
    count = 1 if args.once else args.count
    with tool_node("pher_topic_echo") as (node, executor, stop):
        msgtype, message_class = _resolve(node, executor, stop, args)
        qos = matching_qos(node.get_publishers_info_by_topic(args.topic), depth=args.depth)
        received: list[bytes] = []
        subscription = node.create_subscription(message_class, args.topic, received.append, qos, raw=True)
        printed = 0
        deadline = math.inf if args.timeout is None else time.monotonic() + args.timeout
        while not stop.requested and (count is None or printed < count) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            while received and (count is None or printed < count):
                message = deserialize_message(received.pop(0), message_class)
                print(_render(message, msgtype, args), flush=True)
                printed += 1
        node.destroy_subscription(subscription)
    if printed == 0 and args.timeout is not None and not stop.requested:
        print(f"pher-topic: no message on {args.topic} within {args.timeout:g} s", file=sys.stderr)
        return EXIT_NO_MESSAGE
    return 0


def _rate_report(stamps: deque[float]) -> str:
    intervals = [b - a for a, b in zip(stamps, list(stamps)[1:], strict=False)]
    mean = statistics.fmean(intervals)
    deviation = statistics.pstdev(intervals)
    return (
        f"average rate: {1.0 / mean:.3f}\n"
        f"\tmin: {min(intervals):.3f}s max: {max(intervals):.3f}s std dev: {deviation:.5f}s window: {len(stamps)}"
    )


def cmd_hz(args: argparse.Namespace) -> int:
    with tool_node("pher_topic_hz") as (node, executor, stop):
        _msgtype, message_class = _resolve(node, executor, stop, args)
        qos = matching_qos(node.get_publishers_info_by_topic(args.topic), depth=args.depth)
        stamps: deque[float] = deque(maxlen=args.window)
        node.create_subscription(message_class, args.topic, lambda _raw: stamps.append(time.monotonic()), qos, raw=True)
        deadline = math.inf if args.timeout is None else time.monotonic() + args.timeout
        next_report = time.monotonic() + 1.0
        reported = False
        while not stop.requested and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
            if time.monotonic() >= next_report:
                next_report += 1.0
                if len(stamps) >= 2:
                    print(_rate_report(stamps), flush=True)
                    reported = True
    if not reported and not stop.requested:
        print(f"pher-topic: fewer than 2 messages on {args.topic}, no rate", file=sys.stderr)
        return EXIT_NO_MESSAGE
    return 0


UNKNOWN_NODE_NAME = "_NODE_NAME_UNKNOWN_"
"""What rmw reports for an endpoint whose node's discovery info has not arrived yet."""


def cmd_info(args: argparse.Namespace) -> int:
    with tool_node("pher_topic_info") as (node, executor, stop):
        msgtype = wait_for_topic(node, executor, args.topic, args.wait, stop)
        spin_for(executor, 0.2, stop)  # let the endpoint QoS of every participant arrive
        # node names travel on ros_discovery_info, which can lag the endpoints: wait (bounded) for them
        deadline = time.monotonic() + max(0.5, min(args.wait, 3.0))
        while True:
            publishers = node.get_publishers_info_by_topic(args.topic)
            subscribers = [
                s for s in node.get_subscriptions_info_by_topic(args.topic) if s.node_name != node.get_name()
            ]
            named = all(e.node_name != UNKNOWN_NODE_NAME for e in (*publishers, *subscribers))
            if named or stop.requested or time.monotonic() >= deadline:
                break
            spin_for(executor, 0.05, stop)
        print(f"Type: {msgtype}")
        print(f"Publisher count: {len(publishers)}")
        print(f"Subscription count: {len(subscribers)}")
        for title, endpoints in (("Publishers", publishers), ("Subscriptions", subscribers)):
            print(f"\n{title}:")
            for endpoint in endpoints:
                print(f"  Node name: {endpoint.node_name}")
                print(f"  Node namespace: {endpoint.node_namespace}")
                print(f"  Endpoint type: {getattr(endpoint.endpoint_type, 'name', endpoint.endpoint_type)}")
                print("  QoS profile:")
                for line in describe_qos(endpoint.qos_profile):
                    print(f"    {line}")
    return 0


def cmd_shm_clean(args: argparse.Namespace) -> int:
    from pher_msgs_py.shm import clean_zombies

    report = clean_zombies(args.directory, min_age_s=args.min_age, dry_run=args.dry_run)
    verb = "would remove" if args.dry_run else "removed"
    for name in report.removed:
        print(f"{verb} {args.directory / name}")
    print(
        f"shm-clean: {report.zombie_segments} zombie segment(s) and {report.zombie_ports} zombie port(s), "
        f"{len(report.removed)} file(s) {verb}; {report.segments_in_use} segment(s) and {report.ports_in_use} "
        "port(s) in use"
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pher-topic", description=__doc__.split("\n")[0])
    verbs = parser.add_subparsers(dest="verb", required=True)

    listing = verbs.add_parser("list", help="list topics")
    listing.add_argument("-t", "--show-types", action="store_true", help="also print each topic's type")
    listing.add_argument("--wait", type=float, default=1.5, help="seconds of discovery before listing (default 1.5)")
    listing.set_defaults(func=cmd_list)

    def common(sub: argparse.ArgumentParser) -> None:
        sub.add_argument("topic")
        sub.add_argument("--type", help="message type (package/msg/Name); default: discovered from the graph")
        sub.add_argument("--wait", type=float, default=5.0, help="seconds to wait for the topic to appear (default 5)")
        sub.add_argument("--timeout", type=float, default=None, help="stop after this many seconds")
        sub.add_argument("--depth", type=int, default=100, help="subscription queue depth (default 100)")

    echo = verbs.add_parser("echo", help="print messages as YAML, '---' between them")
    common(echo)
    echo.add_argument("--once", action="store_true", help="print one message and exit")
    echo.add_argument("-n", "--count", type=int, default=None, help="print this many messages and exit")
    echo.add_argument("--field", help="print only this field, e.g. layout.dim or (with --decode) observation")
    echo.add_argument("--no-arr", action="store_true", help="print sequences as their type and length only")
    echo.add_argument("--csv", action="store_true", help="one comma-separated line of values per message")
    echo.add_argument(
        "--decode", action="store_true", help="named fields of labelled records, JSON of specs, weights manifests"
    )
    echo.set_defaults(func=cmd_echo)

    hz = verbs.add_parser("hz", help="print the receive rate every second")
    common(hz)
    hz.add_argument("--window", type=int, default=10000, help="number of messages in the rate window")
    hz.set_defaults(func=cmd_hz)

    info = verbs.add_parser("info", help="type, publishers, subscriptions and their QoS")
    info.add_argument("topic")
    info.add_argument("--wait", type=float, default=5.0, help="seconds to wait for the topic to appear (default 5)")
    info.set_defaults(func=cmd_info)

    from pher_msgs_py.shm import SHM_DIRECTORY

    shm = verbs.add_parser("shm-clean", help="remove Fast DDS shared-memory files whose owner process is dead")
    shm.add_argument("--dry-run", action="store_true", help="only list what would be removed")
    shm.add_argument("--directory", type=Path, default=SHM_DIRECTORY, help=argparse.SUPPRESS)
    shm.add_argument("--min-age", type=float, default=1.0, help="leave lock files younger than S seconds (default 1)")
    shm.set_defaults(func=cmd_shm_clean)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except ToolError as error:
        print(f"pher-topic: error: {error}", file=sys.stderr)
        return EXIT_ERROR
    except BrokenPipeError:  # `pher-topic echo ... | head`
        return 0


if __name__ == "__main__":
    sys.exit(main())
