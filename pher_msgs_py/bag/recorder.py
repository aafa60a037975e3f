"""The ROS-free recorder core: ``(topic, msgtype, cdr_bytes, t_ns)`` → a directory of rosbag2 splits.

Layout written for ``record DIR``::

    DIR/split_0000/metadata.yaml + split_0000.mcap     a complete rosbag2 bag (version 9, MCAP, Jazzy types)
    DIR/split_0001/...

A split is closed (index and ``metadata.yaml`` written) after the message that completes its
``max_episodes``-th episode, or after the message that brings its payload to ``max_bytes``; the next
split opens on the next message. An episode is counted when a step record (``/pher/<sim>/step``) has
``terminated`` or ``truncated`` set. Each message is written in exactly one split, so per-topic counts
summed over the splits equal what was received; latched topics (spec, goal) are therefore only in the
split where they arrived (readers of a directory see all splits; see :mod:`pher_msgs_py.bag.reader`).

Timestamps are the receive times the caller passes, made strictly increasing (``t = max(t, last + 1)``)
so that the time-ordered read-back of a bag reproduces the order of arrival exactly.

If the process dies without :meth:`BagRecorderCore.close`, only the open split lacks its metadata.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml
from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import StoragePlugin, Writer

from pher_msgs_py.bag.cdr import make_rosbags_readable, typestore
from pher_msgs_py.bag.errors import BagError
from pher_msgs_py.topics import sim_id_from_topic

BAG_VERSION: Literal[9] = 9
CHECKSUM_FILE = "pher_checksums.yaml"
"""Written beside ``metadata.yaml`` after a split is closed: size and CRC32 of each storage file.

rosbags writes MCAP chunks without a CRC, so this is what lets a reader tell a corrupted split from a
good one. Other rosbag2 readers ignore the file."""
STEP_TYPE = "std_msgs/msg/Float64MultiArray"
SPLIT_PREFIX = "split_"


def split_name(index: int) -> str:
    return f"{SPLIT_PREFIX}{index:04d}"


def _split_index(name: str) -> int | None:
    digits = name.removeprefix(SPLIT_PREFIX)
    return int(digits) if name.startswith(SPLIT_PREFIX) and digits.isdigit() else None


def is_step_topic(topic: str) -> bool:
    return sim_id_from_topic(topic) is not None and topic.endswith("/step")


@dataclass(frozen=True)
class SplitPolicy:
    """When the recorder closes a split and opens the next one."""

    max_episodes: int | None = None
    """Close after this many completed episodes (all sims together); None: no episode limit."""
    max_bytes: int | None = None
    """Close once the split's message payload reaches this many bytes; None: no size limit."""

    def __post_init__(self) -> None:
        for name in ("max_episodes", "max_bytes"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
                raise ValueError(f"SplitPolicy.{name} must be a positive int or None, got {value!r}")


@dataclass
class SplitState:
    """Counters of one split (open or closed)."""

    index: int
    path: Path
    messages: dict[str, int] = field(default_factory=dict)
    episodes: dict[str, int] = field(default_factory=dict)
    payload_bytes: int = 0

    @property
    def episode_count(self) -> int:
        return sum(self.episodes.values())


@dataclass
class RecorderCounters:
    """Totals over every split written so far."""

    messages: dict[str, int] = field(default_factory=dict)
    episodes: dict[str, int] = field(default_factory=dict)
    reencoded: dict[str, int] = field(default_factory=dict)
    """Messages whose wire bytes rosbags could not read, re-encoded (see :mod:`pher_msgs_py.bag.cdr`)."""
    splits_closed: int = 0


class BagRecorderCore:
    """Writes raw CDR messages into split rosbag2 bags under ``directory``; see the module docstring."""

    def __init__(
        self,
        directory: Path | str,
        policy: SplitPolicy | None = None,
        on_split_closed: Callable[[SplitState], None] | None = None,
        append: bool = False,
    ) -> None:
        """``append``: continue after the highest ``split_NNNN`` already in ``directory`` (a respawned recorder)."""
        self.directory = Path(directory)
        self.policy = policy or SplitPolicy()
        self.on_split_closed = on_split_closed
        existing = sorted(self.directory.iterdir()) if self.directory.exists() else []
        if existing and not append:
            raise BagError(f"{self.directory}: exists and is not empty, not overwriting")
        foreign = [p.name for p in existing if not (p.is_dir() and _split_index(p.name) is not None)]
        if foreign:
            raise BagError(f"{self.directory}: holds {foreign}, which are not {SPLIT_PREFIX}NNNN splits; not appending")
        self.directory.mkdir(parents=True, exist_ok=True)
        self.counters = RecorderCounters()
        self._next_index = max((_split_index(p.name) or 0 for p in existing), default=-1) + 1
        self._writer: Writer | None = None
        self._split: SplitState | None = None
        self._connections: dict[str, Connection] = {}
        self._last_t_ns = 0
        self._closed = False

    @property
    def open_split(self) -> SplitState | None:
        return self._split

    def _open_split(self) -> tuple[Writer, SplitState]:
        index = self._next_index
        self._next_index += 1
        path = self.directory / split_name(index)
        writer = Writer(path, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        self._writer, self._split, self._connections = writer, SplitState(index, path), {}
        return writer, self._split

    def write(
        self, topic: str, msgtype: str, cdr: bytes | memoryview, t_ns: int, offered_qos: Sequence[Qos] = ()
    ) -> None:
        """Append one message (its CDR bytes as received) at receive time ``t_ns``."""
        if self._closed:
            raise BagError(f"{self.directory}: recorder is closed")
        if self._writer is None or self._split is None:
            writer, split = self._open_split()
        else:
            writer, split = self._writer, self._split
        connection = self._connections.get(topic)
        if connection is None:
            connection = writer.add_connection(
                topic, msgtype, typestore=typestore(), offered_qos_profiles=list(offered_qos)
            )
            self._connections[topic] = connection
        elif connection.msgtype != msgtype:
            raise BagError(f"{topic}: type changed from {connection.msgtype} to {msgtype} while recording")
        data, decoded, reencoded = make_rosbags_readable(cdr, msgtype, topic)
        if reencoded:
            self.counters.reencoded[topic] = self.counters.reencoded.get(topic, 0) + 1
        t_ns = max(int(t_ns), self._last_t_ns + 1)
        self._last_t_ns = t_ns
        writer.write(connection, t_ns, data)
        split.messages[topic] = split.messages.get(topic, 0) + 1
        self.counters.messages[topic] = self.counters.messages.get(topic, 0) + 1
        split.payload_bytes += len(data)
        if msgtype == STEP_TYPE and is_step_topic(topic) and closes_episode(decoded):
            sim_id = sim_id_from_topic(topic) or "?"
            split.episodes[sim_id] = split.episodes.get(sim_id, 0) + 1
            self.counters.episodes[sim_id] = self.counters.episodes.get(sim_id, 0) + 1
        if self._split_is_full(split):
            self._close_split()

    def _split_is_full(self, split: SplitState) -> bool:
        policy = self.policy
        return (policy.max_episodes is not None and split.episode_count >= policy.max_episodes) or (
            policy.max_bytes is not None and split.payload_bytes >= policy.max_bytes
        )

    def _close_split(self) -> None:
        writer, split = self._writer, self._split
        self._writer, self._split, self._connections = None, None, {}
        if writer is None or split is None:
            return
        writer.set_custom_data("pher.split_index", str(split.index))
        writer.set_custom_data("pher.episodes", ",".join(f"{k}={v}" for k, v in sorted(split.episodes.items())))
        writer.close()
        write_checksums(split.path)
        self.counters.splits_closed += 1
        if self.on_split_closed is not None:
            self.on_split_closed(split)

    def close(self) -> None:
        """Close the open split (writing its metadata); idempotent."""
        if not self._closed:
            self._close_split()
            self._closed = True


def file_checksum(path: Path) -> tuple[int, int]:
    """``(size in bytes, zlib CRC32)`` of a file, read in 1 MiB blocks."""
    crc = 0
    size = 0
    with path.open("rb") as handle:
        while block := handle.read(1 << 20):
            crc = zlib.crc32(block, crc)
            size += len(block)
    return size, crc


def write_checksums(split: Path) -> None:
    """Record size and CRC32 of the split's storage files in :data:`CHECKSUM_FILE` (tmp + rename)."""
    entries = {}
    for file in sorted(split.glob("*.mcap")):
        size, crc = file_checksum(file)
        entries[file.name] = {"bytes": size, "crc32": crc}
    tmp = split / f"{CHECKSUM_FILE}.tmp"
    tmp.write_text(yaml.safe_dump({"format": "pher_checksums", "version": 1, "files": entries}, sort_keys=True))
    tmp.replace(split / CHECKSUM_FILE)


def closes_episode(message: Any) -> bool:
    """Whether a step record (a rosbags ``Float64MultiArray``) has ``terminated`` or ``truncated`` set.

    Reads the two labelled segments only (a few µs, where a full :meth:`StepRecord.from_msg` costs ~0.4 ms);
    it counts episodes for splitting and never validates: the learner's assembly does that on reading.
    """
    data = message.data
    return any(
        dim.label in ("terminated", "truncated")
        and dim.size == 1
        and 0 <= dim.stride < len(data)
        and data[dim.stride] == 1.0
        for dim in message.layout.dim
    )
