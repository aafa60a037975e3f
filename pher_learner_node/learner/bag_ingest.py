"""Training from bags: recorded step records → complete episodes, through the live learner's assembly.

:func:`episodes_from_bags` reads one or more recorded directories (see :mod:`pher_msgs_py.bag`) and
replays their ``/pher/<sim>/spec`` and ``/pher/<sim>/step`` messages in recorded (= arrival) order through
the same handling as ``learner_node`` (see :class:`_BagStream`) into the same
:class:`~pher_learner_node.learner.episode_assembly.EpisodeAssembler` (``expected_steps`` from the spec), then
flushes it. A bag of ``/pher/*/step`` alone also works (unsized decoding, any episode length). Episodes of
*every* sim are returned with their ``sim_id``; a trainer that keeps eval sims apart filters on it.

Step batches (``/pher/<batch>/step_batch``, :mod:`pher_msgs_py.batch`) are split into their ``(sim_id, record)``
pairs with :func:`pher_msgs_py.batch.decode_steps` and each record goes through the per-sim path, in the batch's
order, so a bag of batches yields the episodes and counters it would if every record had been recorded on its
sim's own ``/pher/<sim>/step``. The sizes are those of the specs that name the batch (``EnvSpec.batch``); with
none in the bag, the batch is decoded unsized. A batch that fails to decode (a sim without its spec among sized
ones, a bad layout or value) counts as one step record and one malformed record and feeds nothing.

Splits that are not closed (recorder killed) or are corrupt are skipped (`pher-bag reindex` recovers them) and listed in
``IngestResult.problems``; ``strict=True`` turns any such problem into a :class:`BagIngestError`.
With several paths, each bag is assembled on its own (episodes never join across bags).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray, String

from pher_learner_node.learner.episode_assembly import AssembledEpisode, AssemblyCounters, DropReason, EpisodeAssembler
from pher_msgs_py import ContractError, EnvSpec, SegmentSizes, StepRecord
from pher_msgs_py.bag import BagError, BagMessage, BagSet, open_bag_set
from pher_msgs_py.bag.recorder import is_step_batch_topic, is_step_topic
from pher_msgs_py.batch import decode_steps
from pher_msgs_py.topics import sim_id_from_topic

STEP_TYPE = "std_msgs/msg/Float64MultiArray"
SPEC_TYPE = "std_msgs/msg/String"
STEP_TOPICS = "/pher/<sim>/step or /pher/<batch>/step_batch"


class BagIngestError(ValueError):
    """A bag cannot be used for training; the message names the path and the problem."""


@dataclass
class IngestResult:
    """What :func:`episodes_from_bags` found."""

    episodes: list[AssembledEpisode] = field(default_factory=list)
    counters: AssemblyCounters = field(default_factory=AssemblyCounters)
    """Assembly counters summed over the bags."""
    specs: dict[str, EnvSpec] = field(default_factory=dict)
    """The last recorded spec of each sim."""
    malformed_records: int = 0
    """Step records that violate the contract (decoded with the spec's sizes), and step batches that do:
    counted, never fed."""
    republished_ignored: int = 0
    """Records equal to their sim's previous one (lockstep republish), skipped before assembly as live."""
    sim_restarts: int = 0
    """Times a sim re-announced a different spec (a respawn, or a re-seed from ``RosGoalEnv.reset(seed=...)``):
    each gets ``EpisodeAssembler.restart_sim`` as live."""
    step_records: int = 0
    """Step records read: one per ``/pher/<sim>/step`` message, one per record of a step batch (one for a
    malformed batch)."""
    problems: list[str] = field(default_factory=list)
    """One line per skipped split, e.g. ``split_0003: not closed (recorder killed?): ...``."""


def _add_counters(total: AssemblyCounters, part: AssemblyCounters) -> None:
    total.stored += part.stored
    total.republished_ignored += part.republished_ignored
    for reason in DropReason:
        total.dropped[reason] += part.dropped[reason]


def _is_spec_topic(topic: str) -> bool:
    return sim_id_from_topic(topic) is not None and topic.endswith("/spec")


class _BagStream:
    """One bag's spec and step messages, in recorded order, handled as ``learner_node`` handles them live.

    - A step record is decoded with its sim's spec sizes; a :class:`ContractError` is counted, not fed.
    - A step batch is split into its records, each then handled as a record of its sim's own step topic.
    - A record equal to the sim's previous one (a lockstep republish after a timeout) is counted and skipped,
      before the assembler, as the node does.
    - A sim that re-announces a *different* spec (respawned or re-seeded) gets ``assembler.restart_sim``.
    """

    def __init__(self, result: IngestResult, first_specs: dict[str, EnvSpec], expected_steps: int | None) -> None:
        self.result = result
        self.first_specs = first_specs
        self.assembler = EpisodeAssembler(expected_steps)
        self.spec_json: dict[str, str] = {}
        self.last_record: dict[str, StepRecord] = {}
        self.records = 0

    def on_spec(self, message: BagMessage) -> None:
        text = deserialize_message(message.cdr, String).data
        try:
            spec = EnvSpec.from_json(text)
        except ContractError as error:
            self.result.problems.append(f"{message.split.name}: {message.topic}: bad spec ignored: {error}")
            return
        previous = self.spec_json.get(spec.sim_id)
        if previous is not None and previous != text:
            self.assembler.restart_sim(spec.sim_id)
            self.last_record.pop(spec.sim_id, None)
            self.result.sim_restarts += 1
        self.spec_json[spec.sim_id] = text
        self.result.specs[spec.sim_id] = spec

    def on_step(self, sim_id: str, message: BagMessage) -> None:
        self.records += 1
        spec = self.result.specs.get(sim_id) or self.first_specs.get(sim_id)
        try:
            record = StepRecord.from_msg(
                deserialize_message(message.cdr, Float64MultiArray), None if spec is None else spec.sizes
            )
        except ContractError:
            self.result.malformed_records += 1
            return
        self._feed(sim_id, record)

    def on_step_batch(self, batch_id: str, message: BagMessage) -> None:
        specs = {**self.first_specs, **self.result.specs}
        sizes: dict[str, SegmentSizes] = {sim: spec.sizes for sim, spec in specs.items() if spec.batch == batch_id}
        try:
            entries = decode_steps(deserialize_message(message.cdr, Float64MultiArray), sizes or None)
        except ContractError:
            self.records += 1
            self.result.malformed_records += 1
            return
        for sim_id, record in entries:
            self.records += 1
            self._feed(sim_id, record)

    def _feed(self, sim_id: str, record: StepRecord) -> None:
        last = self.last_record.get(sim_id)
        if last is not None and (last.episode, last.step) == (record.episode, record.step) and last.equals(record):
            self.result.republished_ignored += 1
            return
        self.last_record[sim_id] = record
        episode = self.assembler.add(sim_id, record)
        if episode is not None:
            self.result.episodes.append(episode)


def _first_specs(bag_set: BagSet, spec_topics: set[str]) -> dict[str, EnvSpec]:
    specs: dict[str, EnvSpec] = {}
    for message in bag_set.messages(spec_topics):
        try:
            spec = EnvSpec.from_msg(deserialize_message(message.cdr, String))
        except ContractError:
            continue  # reported by the main pass
        specs.setdefault(spec.sim_id, spec)
    return specs


def episodes_from_bags(
    paths: Sequence[Path | str], expected_steps: int | None = None, strict: bool = False
) -> IngestResult:
    """Assemble the episodes of every bag in ``paths``; see the module docstring.

    ``expected_steps``: the episode length the assembler requires; None takes ``max_episode_steps`` of the
    bag's first recorded spec, as the live learner does (any length if the bag holds no spec).
    Raises :class:`BagIngestError` for a path that is not a bag, a bag without any readable step
    record, or (``strict``) any skipped split.
    """
    if not paths:
        raise BagIngestError("no bag paths given")
    result = IngestResult()
    for path in paths:
        try:
            bag_set = open_bag_set(path)
        except BagError as error:
            raise BagIngestError(str(error)) from None
        topics = {t.topic for split in bag_set.splits for t in split.topics}
        spec_topics = {t for t in topics if _is_spec_topic(t)}
        step_topics = {t for t in topics if is_step_topic(t)}
        batch_topics = {t for t in topics if is_step_batch_topic(t)}
        first_specs = _first_specs(bag_set, spec_topics)
        if expected_steps is None and first_specs:
            steps: int | None = next(iter(first_specs.values())).max_episode_steps
        else:
            steps = expected_steps
        stream = _BagStream(result, first_specs, steps)
        for message in bag_set.messages(spec_topics | step_topics | batch_topics):
            sim_id = sim_id_from_topic(message.topic)
            if sim_id is None:
                continue
            if message.topic in spec_topics and message.msgtype == SPEC_TYPE:
                stream.on_spec(message)
            elif message.topic in step_topics and message.msgtype == STEP_TYPE:
                stream.on_step(sim_id, message)
            elif message.topic in batch_topics and message.msgtype == STEP_TYPE:
                stream.on_step_batch(sim_id, message)
        stream.assembler.flush()
        _add_counters(result.counters, stream.assembler.counters)
        result.step_records += stream.records
        problems = list(dict.fromkeys(str(p) for p in bag_set.problems))
        result.problems.extend(f"{bag_set.path}: {p}" for p in problems)
        if strict and problems:
            raise BagIngestError(f"{bag_set.path}: {problems[0]}")
        if stream.records == 0:
            detail = "; ".join(problems) if problems else f"no {STEP_TYPE} messages on {STEP_TOPICS}"
            raise BagIngestError(f"{bag_set.path}: no step records to train from ({detail})")
    return result
