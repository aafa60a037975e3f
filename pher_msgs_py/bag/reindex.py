"""``pher-bag reindex``: recover the intact part of splits that are unclosed, truncated or damaged.

The counterpart of ``ros2 bag reindex``. For every split of a directory (see
:mod:`pher_msgs_py.bag.reader`) that is not readable as it is:

1. **Scan** its MCAP file record by record from the start (:func:`scan_mcap`). Each record is framed by
   an opcode and a length. A Chunk record is kept only if its content matches the CRC32 the writer put
   in it; a chunk that does not (a flipped byte) is *skipped* and its messages counted as lost from the
   message index records that follow it. The scan stops at the first record that runs past the end of
   the file (truncated, or an unclosed split's end) or whose framing cannot be read: everything from
   there on is lost. The summary section (after DataEnd) is not needed and not read.
2. **Write** the intact messages, in their order and with their timestamps, into a new closed MCAP file,
   and ``metadata.yaml`` + checksums for it. The original storage file (and metadata, if any) are kept
   beside it as ``*.orig``: reindexing never deletes a byte.
3. **Report** per split what was lost (:class:`SplitRecovery`): bytes, messages (exact for damaged
   chunks; for a truncated tail, what its partly written chunk holds is unknown), and, over the whole
   directory, the episodes left incomplete (a sim's episode with a missing step or no closing step).

A split that is readable (closed, checksums match) is never touched. A second reindex finds nothing to do.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from enum import Enum
from io import BytesIO
from pathlib import Path
from typing import BinaryIO

import yaml
from mcap.data_stream import ReadDataStream
from mcap.records import Channel, Chunk, Message, MessageIndex, Schema
from mcap.stream_reader import breakup_chunk
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray

from pher_msgs_py.bag.cdr import typestore
from pher_msgs_py.bag.errors import BagError, CorruptSplitError, SplitNotClosedError
from pher_msgs_py.bag.reader import candidate_splits, open_bag_set, summarize_split
from pher_msgs_py.bag.recorder import (
    CHECKSUM_FILE,
    STEP_TYPE,
    batch_closed_episodes,
    closes_episode,
    is_step_batch_topic,
    is_step_topic,
    write_checksums,
)
from pher_msgs_py.bag.split_writer import SplitWriter
from pher_msgs_py.errors import ContractError
from pher_msgs_py.step import StepRecord

MCAP_MAGIC = b"\x89MCAP0\r\n"
OPCODE_SCHEMA, OPCODE_CHANNEL, OPCODE_MESSAGE, OPCODE_CHUNK = 0x03, 0x04, 0x05, 0x06
OPCODE_MESSAGE_INDEX, OPCODE_DATA_END, OPCODE_FOOTER = 0x07, 0x0F, 0x02
ORIGINAL_SUFFIX = ".orig"
RECORD_FRAME = 9  # opcode (1) + length (8)


class RecoveryStatus(Enum):
    INTACT = "intact"
    """Readable as it is: not touched."""
    RECOVERED = "recovered"
    """Rewritten from its intact records."""
    UNRECOVERABLE = "unrecoverable"
    """No MCAP file, or not an MCAP file: left as it is."""


@dataclass(frozen=True)
class DamagedChunk:
    offset: int
    record_bytes: int
    messages: int
    """From the chunk's message index records (0 if those are lost too)."""
    reason: str


@dataclass
class McapScan:
    """What :func:`scan_mcap` found in one file (filled in while its messages are iterated)."""

    file_bytes: int = 0
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: int = 0
    orphan_messages: int = 0
    """Messages whose channel definition was not recovered (it was in a damaged chunk): lost."""
    intact_chunks: int = 0
    damaged_chunks: list[DamagedChunk] = field(default_factory=list)
    unreadable_from: int | None = None
    """Offset where the scan stopped before a DataEnd record (truncated, unclosed or garbled), else None."""
    unreadable_reason: str = ""
    tail_messages: int = 0
    """Messages lost at the end: the whole Message records of a chunk cut off by the end of the file (their CRC
    cannot be checked), or, for a split that was closed, all that its metadata.yaml counts beyond the rest."""

    @property
    def bytes_lost(self) -> int:
        tail = self.file_bytes - self.unreadable_from if self.unreadable_from is not None else 0
        return tail + sum(c.record_bytes for c in self.damaged_chunks)

    @property
    def messages_lost(self) -> int:
        return sum(c.messages for c in self.damaged_chunks) + self.tail_messages + self.orphan_messages


def _records(handle: BinaryIO, size: int, scan: McapScan) -> Iterator[tuple[int, int, bytes]]:
    """``(offset, opcode, body)`` of each whole record after the magic; sets ``unreadable_from`` where it stops."""
    offset = len(MCAP_MAGIC)
    while True:
        frame = handle.read(RECORD_FRAME)
        if len(frame) < RECORD_FRAME:
            if offset < size:
                scan.unreadable_from, scan.unreadable_reason = offset, "ends inside a record header (truncated)"
            else:
                scan.unreadable_from, scan.unreadable_reason = offset, "ends after a whole record (unclosed)"
            return
        opcode, length = struct.unpack("<BQ", frame)
        if offset + RECORD_FRAME + length > size:
            scan.unreadable_from = offset
            scan.unreadable_reason = f"record 0x{opcode:02x} of {length} bytes runs past the end (truncated)"
            if opcode == OPCODE_CHUNK:
                scan.tail_messages = _count_tail_messages(handle.read(size - offset - RECORD_FRAME))
            return
        yield offset, opcode, handle.read(length)
        offset += RECORD_FRAME + length
        if opcode == OPCODE_DATA_END:
            return


def _count_tail_messages(partial_chunk: bytes) -> int:
    """Whole Message records inside an uncompressed chunk cut off by the end of the file."""
    header = 8 + 8 + 8 + 4  # start, end, uncompressed size, crc
    if len(partial_chunk) < header + 4:
        return 0
    (compression_length,) = struct.unpack_from("<I", partial_chunk, header)
    if compression_length:
        return 0  # compressed: nothing can be read from a part
    count, position = 0, header + 4 + 8
    while position + RECORD_FRAME <= len(partial_chunk):
        opcode, length = struct.unpack_from("<BQ", partial_chunk, position)
        position += RECORD_FRAME + length
        if position > len(partial_chunk):
            break
        count += opcode == OPCODE_MESSAGE
    return count


def _chunk_records(body: bytes) -> list[object]:
    """The records of one Chunk record, after checking its CRC32; raises on any damage."""
    chunk = Chunk.read(ReadDataStream(BytesIO(body)))
    if not chunk.compression and chunk.uncompressed_crc:
        actual = zlib.crc32(chunk.data)
        if actual != chunk.uncompressed_crc:
            raise ValueError(f"CRC32 {actual:08x} differs from {chunk.uncompressed_crc:08x} written in the chunk")
    if len(chunk.data) and not chunk.uncompressed_size:
        raise ValueError("chunk claims 0 bytes of content")
    return list(breakup_chunk(chunk, validate_crc=True))


def scan_mcap(path: Path, scan: McapScan) -> Iterator[tuple[Channel, Message]]:
    """Yield every intact message of an MCAP file with its channel, in file order; fills ``scan``.

    Memory stays bounded (one chunk at a time). Raises :class:`BagError` if the file is no MCAP file.
    """
    scan.file_bytes = path.stat().st_size
    with path.open("rb") as handle:
        if handle.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise BagError(f"{path}: not an MCAP file (bad magic)")
        damaged = False
        for offset, opcode, body in _records(handle, scan.file_bytes, scan):
            if opcode == OPCODE_MESSAGE_INDEX and damaged:
                last = scan.damaged_chunks[-1]
                try:
                    count = len(MessageIndex.read(ReadDataStream(BytesIO(body))).records)
                except Exception:  # a damaged index: its count is unknown
                    count = 0
                scan.damaged_chunks[-1] = DamagedChunk(
                    last.offset, last.record_bytes, last.messages + count, last.reason
                )
                continue
            damaged = False
            try:
                if opcode == OPCODE_CHUNK:
                    records = _chunk_records(body)
                    scan.intact_chunks += 1
                elif opcode in (OPCODE_SCHEMA, OPCODE_CHANNEL, OPCODE_MESSAGE):
                    stream = ReadDataStream(BytesIO(body))
                    reader = {OPCODE_SCHEMA: Schema.read, OPCODE_CHANNEL: Channel.read}.get(opcode)
                    records = [reader(stream) if reader else Message.read(stream, len(body))]
                else:
                    continue
            except Exception as error:  # struct/EndOfFile/CRC/decompression errors: this record is damaged
                if opcode != OPCODE_CHUNK:
                    scan.unreadable_from = offset
                    scan.unreadable_reason = f"record 0x{opcode:02x} unreadable ({type(error).__name__}: {error})"
                    return
                scan.damaged_chunks.append(DamagedChunk(offset, RECORD_FRAME + len(body), 0, f"{error}"))
                damaged = True
                continue
            for record in records:
                if isinstance(record, Schema):
                    scan.schemas[record.id] = record
                elif isinstance(record, Channel):
                    scan.channels[record.id] = record
                elif isinstance(record, Message):
                    channel = scan.channels.get(record.channel_id)
                    if channel is None:
                        scan.orphan_messages += 1
                        continue
                    scan.messages += 1
                    yield channel, record


@dataclass
class SplitRecovery:
    """What reindex did with one split."""

    split: Path
    status: RecoveryStatus
    reason: str = ""
    """Why the split needed recovery (the reader's error)."""
    messages_recovered: int = 0
    messages_lost: int = 0
    """In damaged chunks (exact), in chunks cut off at the end, and on channels whose definition was lost."""
    bytes_lost: int = 0
    damaged_chunks: list[DamagedChunk] = field(default_factory=list)
    unreadable_from: int | None = None
    unreadable_reason: str = ""

    def describe(self) -> str:
        name = self.split.name
        if self.status is RecoveryStatus.INTACT:
            return f"{name}: intact, not touched"
        if self.status is RecoveryStatus.UNRECOVERABLE:
            return f"{name}: cannot recover: {self.reason}"
        parts = [f"{name}: recovered {self.messages_recovered} messages ({self.reason})"]
        parts.append(f"lost {self.bytes_lost} bytes, {self.messages_lost} messages")
        for chunk in self.damaged_chunks:
            parts.append(f"skipped damaged chunk at byte {chunk.offset} ({chunk.messages} messages): {chunk.reason}")
        if self.unreadable_from is not None:
            parts.append(
                f"unreadable from byte {self.unreadable_from}: {self.unreadable_reason}; messages the recorder "
                "had not yet written in a chunk when it stopped are not in the file"
            )
        return "; ".join(parts)


@dataclass(frozen=True)
class IncompleteEpisode:
    sim_id: str
    episode: int
    steps: int
    """Distinct steps present."""
    last_step: int
    closed: bool
    splits: tuple[str, ...]

    def describe(self) -> str:
        ending = "closed" if self.closed else "no closing step"
        return (
            f"{self.sim_id} episode {self.episode}: {self.steps} of steps 0..{self.last_step} present, {ending} "
            f"(in {', '.join(self.splits)})"
        )


@dataclass
class ReindexReport:
    splits: list[SplitRecovery] = field(default_factory=list)
    incomplete_episodes: list[IncompleteEpisode] = field(default_factory=list)

    @property
    def recovered(self) -> list[SplitRecovery]:
        return [s for s in self.splits if s.status is RecoveryStatus.RECOVERED]


def _storage_file(split: Path) -> Path | None:
    files = sorted(split.glob("*.mcap"))
    preferred = split / f"{split.name}.mcap"
    return preferred if preferred in files else (files[0] if files else None)


def _metadata_message_count(split: Path) -> int | None:
    """The message count a closed split's ``metadata.yaml`` states, if it is readable."""
    try:
        info = yaml.safe_load((split / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        return int(info["message_count"])
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError):
        return None


def recover_split(split: Path, reason: str) -> SplitRecovery:
    """Rewrite one split from its intact records (see the module docstring); the original is kept as ``*.orig``."""
    source = _storage_file(split)
    if source is None:
        return SplitRecovery(split, RecoveryStatus.UNRECOVERABLE, f"{reason}; and it holds no .mcap file")
    temporary_name = f"{source.name}.reindex.tmp"
    (split / temporary_name).unlink(missing_ok=True)  # left by an interrupted reindex
    writer = SplitWriter(split, chunk_bytes=1 << 20, file_name=temporary_name)
    scan = McapScan()
    episodes: dict[str, int] = {}
    registered: set[int] = set()
    unusable: set[int] = set()
    try:
        for channel, message in scan_mcap(source, scan):
            if channel.id not in registered:
                schema = scan.schemas.get(channel.schema_id)
                try:
                    if schema is None:
                        raise KeyError(channel.schema_id)
                    qos = channel.metadata.get("offered_qos_profiles", "")
                    writer.add_connection(channel.topic, schema.name, qos)
                except KeyError:  # its schema was in a damaged chunk, or is no Jazzy type: its messages are lost
                    unusable.add(channel.id)
                registered.add(channel.id)
            if channel.id in unusable:
                scan.orphan_messages += 1
                scan.messages -= 1
                continue
            writer.write(channel.topic, message.log_time, message.data, message.sequence)
            if is_step_topic(channel.topic) and writer.msgtype(channel.topic) == STEP_TYPE:
                try:
                    done = closes_episode(typestore().deserialize_cdr(message.data, STEP_TYPE))
                except Exception:  # rosbags' assorted decode errors: not a countable step record
                    done = False
                if done:
                    sim_id = channel.topic.split("/")[2]
                    episodes[sim_id] = episodes.get(sim_id, 0) + 1
            elif is_step_batch_topic(channel.topic) and writer.msgtype(channel.topic) == STEP_TYPE:
                try:
                    closed = batch_closed_episodes(typestore().deserialize_cdr(message.data, STEP_TYPE))
                except Exception:  # as above: not a countable step batch
                    closed = []
                for sim_id in closed:  # each episode a step batch closed, under the sim its labels name
                    episodes[sim_id] = episodes.get(sim_id, 0) + 1
    except (BagError, OSError) as error:
        writer.finish()
        (split / temporary_name).unlink(missing_ok=True)
        return SplitRecovery(split, RecoveryStatus.UNRECOVERABLE, f"{reason}; {error}")
    entries = writer.finish()
    written = _metadata_message_count(split)
    if written is not None:  # a closed split's metadata says how many there were: the exact loss
        scan.tail_messages += max(0, written - scan.messages - scan.messages_lost)
    recovery = SplitRecovery(
        split, RecoveryStatus.RECOVERED, reason,
        messages_recovered=scan.messages,
        messages_lost=scan.messages_lost,
        bytes_lost=scan.bytes_lost,
        damaged_chunks=scan.damaged_chunks,
        unreadable_from=scan.unreadable_from,
        unreadable_reason=scan.unreadable_reason,
    )  # fmt: skip
    for stale in (split / "metadata.yaml", split / CHECKSUM_FILE):
        if stale.exists():
            stale.replace(stale.with_name(stale.name + ORIGINAL_SUFFIX))
    source.replace(source.with_name(source.name + ORIGINAL_SUFFIX))
    (split / temporary_name).replace(source)
    custom = {
        "pher.split_index": split.name.split("_")[-1].lstrip("0") or "0",
        "pher.episodes": ",".join(f"{k}={v}" for k, v in sorted(episodes.items())),
        "pher.reindexed": f"{recovery.messages_recovered} messages recovered; lost {recovery.bytes_lost} bytes, "
        f"{recovery.messages_lost} messages",
    }
    writer.write_metadata(entries, custom, file_name=source.name)
    write_checksums(split)
    return recovery


def incomplete_episodes(directory: Path) -> list[IncompleteEpisode]:
    """Episodes of the readable splits with a missing step or without a closing step."""
    bag_set = open_bag_set(directory)
    topics = {t.topic for s in bag_set.splits for t in s.topics if is_step_topic(t.topic)}
    seen: dict[tuple[str, int], tuple[set[int], bool, list[str]]] = {}
    for message in bag_set.messages(topics):
        if message.msgtype != STEP_TYPE:
            continue
        try:
            record = StepRecord.from_msg(deserialize_message(message.cdr, Float64MultiArray))
        except ContractError:
            continue
        key = (message.topic.split("/")[2], record.episode)
        steps, closed, splits = seen.setdefault(key, (set(), False, []))
        steps.add(record.step)
        if message.split.name not in splits:
            splits.append(message.split.name)
        seen[key] = (steps, closed or record.done, splits)
    result = []
    for (sim_id, episode), (steps, closed, splits) in sorted(seen.items()):
        last = max(steps)
        if not closed or len(steps) != last + 1:
            result.append(IncompleteEpisode(sim_id, episode, len(steps), last, closed, tuple(splits)))
    return result


def last_sequences(directory: Path) -> dict[str, int]:
    """The last publication sequence number per topic in the highest split of a recorded directory ({} if none).

    A respawned recorder starts its gap counts from these, so the messages published while no recorder ran
    (and those its killed predecessor had not yet written) are counted.
    """
    splits = [p for p in candidate_splits(directory) if p.is_dir()] if any(directory.iterdir()) else []
    for split in reversed(splits):
        source = _storage_file(split)
        if source is None:
            continue
        last: dict[str, int] = {}
        try:
            for channel, message in scan_mcap(source, McapScan()):
                if message.sequence:
                    last[channel.topic] = message.sequence
        except (BagError, OSError):
            continue
        return last
    return {}


def reindex(directory: Path | str) -> ReindexReport:
    """Recover every split of ``directory`` that is not readable; intact splits are not touched."""
    path = Path(directory)
    report = ReindexReport()
    for split in candidate_splits(path):
        try:
            summarize_split(split)
            report.splits.append(SplitRecovery(split, RecoveryStatus.INTACT))
            continue
        except SplitNotClosedError:
            reason = "not closed"
        except CorruptSplitError as error:
            reason = error.detail
        except BagError as error:
            reason = str(error)
        report.splits.append(recover_split(split, reason))
    report.incomplete_episodes = incomplete_episodes(path)
    return report
