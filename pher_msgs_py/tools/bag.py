"""``pher-bag``: ``info`` and ``reindex`` of a recorded directory (or of one rosbag2 bag).

``info DIR`` prints, like ``ros2 bag info``, the duration, start and end, message count, each topic
with its type and count, and the episodes per sim, summed over all splits (those closed inside step batches,
``/pher/<batch>/step_batch``, under the sims their labels name), then one line per split
(``closed``, or why it cannot be read: ``split_0003: not closed (recorder killed?)``).

``reindex DIR`` (like ``ros2 bag reindex``) recovers every split that is unclosed (recorder killed),
truncated or damaged: it keeps the intact chunks, writes the split's ``metadata.yaml`` and checksums, keeps
the original files as ``*.orig``, and reports the bytes, messages and episodes lost. Intact splits are not
touched (see :mod:`pher_msgs_py.bag.reindex`). Afterwards ``info``, ``episodes`` and ``--from-bag`` use them.

The installed ``pher-bag`` adds ``episodes DIR``, which assembles the step records as training does; it is
the learner's (:mod:`pher_learner_node.learner.bag_cli`), given to :func:`main` as a :class:`BagVerb`, because this
package must not import the learner.

Exit status: 0 when every split is readable (``reindex``: is, or was recovered), 1 when some split is not
(the others are still reported), 2 when DIR is not a bag at all.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray

from pher_msgs_py import batch
from pher_msgs_py.bag import BagError, open_bag_set
from pher_msgs_py.bag.reader import BagSet
from pher_msgs_py.bag.recorder import STEP_TYPE, is_step_batch_topic, is_step_topic
from pher_msgs_py.errors import ContractError
from pher_msgs_py.exit_codes import ExitCode
from pher_msgs_py.step import StepRecord
from pher_msgs_py.topics import sim_id_from_topic


@dataclass(frozen=True)
class BagVerb:
    """A verb another package adds to ``pher-bag``: ``run`` gets the opened bag set and the parsed arguments."""

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[BagSet, argparse.Namespace], None]


def _time(t_ns: int) -> str:
    stamp = datetime.fromtimestamp(t_ns / 1e9, tz=UTC)
    return f"{stamp:%b %d %Y %H:%M:%S.%f} ({t_ns / 1e9:.9f})"


def episodes_per_sim(bag_set: BagSet) -> dict[str, int]:
    """Completed episodes per sim: the recorder's own count, or counted from the step records, those of step
    batches included (each valid batch's closing records, under the sims they name)."""
    counts: dict[str, int] = {}
    uncounted = []
    for split in bag_set.splits:
        written = split.custom_data.get("pher.episodes")
        if written is None:
            uncounted.append(split.path)
            continue
        for item in filter(None, written.split(",")):
            sim, _, count = item.partition("=")
            counts[sim] = counts.get(sim, 0) + int(count)
    if uncounted:
        step_topics = {
            t.topic
            for s in bag_set.splits
            if s.path in uncounted
            for t in s.topics
            if is_step_topic(t.topic) or is_step_batch_topic(t.topic)
        }
        for message in bag_set.messages(step_topics):
            if message.split not in uncounted or message.msgtype != STEP_TYPE:
                continue
            for sim in _closed_episodes(message.topic, deserialize_message(message.cdr, Float64MultiArray)):
                counts[sim] = counts.get(sim, 0) + 1
    return counts


def _closed_episodes(topic: str, message: Float64MultiArray) -> list[str]:
    """The sims whose episodes a valid step record or step batch closes (a batch is valid or not as a whole)."""
    try:
        if is_step_topic(topic):
            return [sim_id_from_topic(topic) or "?"] if StepRecord.from_msg(message).done else []
        return [sim for sim, record in batch.decode_steps(message) if record.done]
    except ContractError:
        return []


def cmd_info(bag_set: BagSet) -> None:
    splits = bag_set.splits
    count = sum(s.message_count for s in splits)
    nonempty = [s for s in splits if s.message_count]
    start = min((s.start_ns for s in nonempty), default=0)
    end = max((s.end_ns for s in nonempty), default=0)
    topics: dict[str, tuple[str, int]] = {}
    for split in splits:
        for topic in split.topics:
            previous = topics.get(topic.topic, (topic.msgtype, 0))
            topics[topic.topic] = (topic.msgtype, previous[1] + topic.count)
    size = sum(f.stat().st_size for s in splits for f in s.storage_files if f.exists())
    print(f"Files:             {bag_set.path}")
    print(f"Bag size:          {size / 1e6:.3f} MB")
    print("Storage id:        mcap")
    print(f"Splits:            {len(splits)} readable, {len(bag_set.problems)} not")
    print(f"Duration:          {(end - start) / 1e9:.9f}s")
    print(f"Start:             {_time(start) if nonempty else '-'}")
    print(f"End:               {_time(end) if nonempty else '-'}")
    print(f"Messages:          {count}")
    print("Topic information:")
    width = max((len(t) for t in topics), default=0)
    for name, (msgtype, topic_count) in sorted(topics.items()):
        print(f"  Topic: {name:<{width}} | Type: {msgtype} | Count: {topic_count} | Serialization Format: cdr")
    print("Episodes per sim (step records closing an episode; `episodes` validates them):")
    for sim, episodes in sorted(episodes_per_sim(bag_set).items()):
        print(f"  {sim}: {episodes}")
    print("Splits:")
    for split in splits:
        print(f"  {split.path.name}: closed, {split.message_count} messages, {split.duration_ns / 1e9:.3f}s")
    for problem in bag_set.problems:
        print(f"  {problem}")


def cmd_reindex(directory: Path) -> int:
    from pher_msgs_py.bag.reindex import RecoveryStatus, reindex

    report = reindex(directory)
    for split in report.splits:
        print(split.describe())
    recovered = report.recovered
    unrecoverable = [s for s in report.splits if s.status is RecoveryStatus.UNRECOVERABLE]
    print(
        f"reindex: {len(recovered)} split(s) recovered, {len(report.splits) - len(recovered) - len(unrecoverable)} "
        f"intact, {len(unrecoverable)} not recoverable; lost {sum(s.bytes_lost for s in recovered)} bytes, "
        f"{sum(s.messages_lost for s in recovered)} messages"
    )
    print(f"episodes incomplete in the bag: {len(report.incomplete_episodes)}")
    for episode in report.incomplete_episodes:
        print(f"  {episode.describe()}")
    return ExitCode.FAILURE if unrecoverable else 0


def build_parser(extra_verbs: Sequence[BagVerb] = ()) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pher-bag", description=__doc__.split("\n")[0])
    verbs = parser.add_subparsers(dest="verb", required=True)
    info = verbs.add_parser("info", help="duration, topics, types, counts, episodes per sim, splits")
    info.add_argument("directory", type=Path)
    for verb in extra_verbs:
        extra = verbs.add_parser(verb.name, help=verb.help)
        extra.add_argument("directory", type=Path)
        verb.add_arguments(extra)
    reindex = verbs.add_parser(
        "reindex", help="recover unclosed, truncated or damaged splits (never touches intact ones)"
    )
    reindex.add_argument("directory", type=Path)
    return parser


def main(argv: list[str] | None = None, extra_verbs: Sequence[BagVerb] = ()) -> int:
    """Run ``pher-bag``; ``extra_verbs`` are verbs of packages above this one (the learner's ``episodes``)."""
    args = build_parser(extra_verbs).parse_args(argv)
    if args.verb == "reindex":
        try:
            return cmd_reindex(args.directory)
        except BagError as error:
            print(f"pher-bag: error: {error}", file=sys.stderr)
            return ExitCode.CONFIG_ERROR
    try:
        bag_set = open_bag_set(args.directory)
    except BagError as error:
        print(f"pher-bag: error: {error}", file=sys.stderr)
        return ExitCode.CONFIG_ERROR
    if args.verb == "info":
        cmd_info(bag_set)
    else:
        next(verb for verb in extra_verbs if verb.name == args.verb).run(bag_set, args)
    for problem in bag_set.problems:
        print(f"pher-bag: warning: {problem}", file=sys.stderr)
    return ExitCode.FAILURE if bag_set.problems else 0


if __name__ == "__main__":
    sys.exit(main())
