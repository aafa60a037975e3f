"""One split written with the ``mcap`` library: a CRC per chunk, and a chunk flushed on time and on size.

A split is ``split_NNNN/split_NNNN.mcap`` plus, once closed, ``metadata.yaml`` (rosbag2 version 9, see
:mod:`pher_msgs_py.bag.metadata`). The MCAP file follows rosbag2's MCAP profile (``ros2`` profile,
``ros2msg`` schemas from the Jazzy typestore, ``cdr`` channels with ``offered_qos_profiles`` metadata),
so rosbags and ``ros2 bag`` read it.

**Bounded loss.** Messages are appended to an in-memory chunk; the chunk is written to the file (one MCAP
Chunk record with the CRC32 of its content, then its message indexes) as soon as it holds ``chunk_bytes``
or when :meth:`SplitWriter.flush_if_due` finds it older than ``chunk_period_s``. The recorder calls
``flush_if_due`` on every message and from a timer, so a process killed at time ``t`` has on disk every
message received before ``t - chunk_period_s - timer period`` (and at most ``chunk_bytes`` of payload
is in memory). Written chunks are in the kernel's page cache, which survives the process (not a power
loss: there is no fsync). Each flush costs one write call and the chunk's framing (~100 bytes + 16 bytes
per message of index).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from io import BufferedWriter
from pathlib import Path

from mcap.writer import CompressionType, IndexType, Writer
from rosbags.interfaces import Qos
from rosbags.rosbag2.metadata import dump_qos_v9

from pher_msgs_py.bag.cdr import typestore
from pher_msgs_py.bag.metadata import TopicEntry, write_metadata

PROFILE = "ros2"
LIBRARY = "pher_msgs_py (mcap 1.6)"
DEFAULT_CHUNK_BYTES = 1 << 20
DEFAULT_CHUNK_PERIOD_S = 1.0


def qos_text(offered_qos: Sequence[Qos]) -> str:
    """rosbag2's ``offered_qos_profiles`` channel metadata: the version-9 YAML list."""
    import yaml

    return str(yaml.safe_dump(dump_qos_v9(list(offered_qos)), default_flow_style=False)).strip()


def schema_text(msgtype: str) -> tuple[str, str]:
    """``(ros2msg definition, RIHS01 hash)`` of a Jazzy type, as rosbag2 stores them."""
    store = typestore()
    definition, _ = store.generate_msgdef(msgtype, ros_version=2)
    return definition, store.hash_rihs01(msgtype)


class SplitWriter:
    """Writes one split directory; see the module docstring."""

    def __init__(
        self,
        path: Path,
        chunk_bytes: int = DEFAULT_CHUNK_BYTES,
        chunk_period_s: float = DEFAULT_CHUNK_PERIOD_S,
        file_name: str | None = None,
    ) -> None:
        """``file_name``: the MCAP file's name in ``path`` (default ``<split>.mcap``; ``path`` then must not exist)."""
        if chunk_bytes < 1 or not chunk_period_s > 0:
            raise ValueError(f"chunk_bytes must be >= 1 and chunk_period_s > 0, got {chunk_bytes}, {chunk_period_s}")
        self.path = path
        self.file = path / (file_name or f"{path.name}.mcap")
        path.mkdir(parents=True, exist_ok=file_name is not None)
        self._stream: BufferedWriter = self.file.open("xb")
        self._writer = Writer(
            self._stream,
            chunk_size=chunk_bytes,
            compression=CompressionType.NONE,
            index_types=IndexType.ALL,
            enable_crcs=True,
        )
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self.chunk_period_s = chunk_period_s
        self._topics: dict[str, tuple[int, TopicEntry]] = {}  # the entry's count is 0: see _counts
        self._counts: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._pending = 0
        self._pending_since = 0.0
        self.start_ns: int | None = None
        self.end_ns = 0
        self.chunks_flushed = 0

    def add_connection(self, topic: str, msgtype: str, offered_qos: Sequence[Qos] | str = ()) -> int:
        """Register a topic (schema + channel); returns its channel id.

        ``offered_qos``: rosbags QoS profiles, or rosbag2's YAML text of them (as read back from a channel).
        """
        schema_id = self._schemas.get(msgtype)
        definition, digest = schema_text(msgtype)
        if schema_id is None:
            schema_id = self._writer.register_schema(msgtype, "ros2msg", definition.encode())
            self._schemas[msgtype] = schema_id
        qos = offered_qos if isinstance(offered_qos, str) else qos_text(offered_qos)
        channel_id = self._writer.register_channel(topic, "cdr", schema_id, {"offered_qos_profiles": qos})
        self._topics[topic] = (channel_id, TopicEntry(topic, msgtype, qos, digest, 0))
        self._counts[topic] = 0
        return channel_id

    def msgtype(self, topic: str) -> str | None:
        entry = self._topics.get(topic)
        return entry[1].msgtype if entry else None

    def write(self, topic: str, t_ns: int, data: bytes, sequence: int = 0) -> None:
        """Append one message to the pending chunk (``add_connection`` first).

        ``sequence``: the publisher's sequence number (MCAP's Message.sequence, uint32; 0: unknown), which lets
        a reader of the bag count the messages the recorder missed (:mod:`pher_msgs_py.drops`).
        """
        channel_id = self._topics[topic][0]
        self._writer.add_message(
            channel_id, log_time=t_ns, data=data, publish_time=t_ns, sequence=int(sequence) & 0xFFFFFFFF
        )
        self._counts[topic] += 1
        if self.start_ns is None:
            self.start_ns = t_ns
        self.end_ns = t_ns
        if self._pending == 0:
            self._pending_since = time.monotonic()
        self._pending += 1

    def flush_if_due(self, now: float | None = None) -> bool:
        """Write the pending chunk if it is older than ``chunk_period_s``; True when it did."""
        if self._pending and (time.monotonic() if now is None else now) - self._pending_since >= self.chunk_period_s:
            self.flush()
            return True
        return False

    def flush(self) -> None:
        """Write the pending chunk (with its CRC and index) to the file now."""
        if self._pending:
            self._writer.flush()
            self._pending = 0
            self.chunks_flushed += 1

    def finish(self) -> list[TopicEntry]:
        """Write the last chunk and the MCAP summary, close the file; returns the topics with their counts."""
        self._writer.finish()
        self._stream.close()
        return [entry.counted(self._counts[topic]) for topic, (_, entry) in self._topics.items()]

    def close(self, custom_data: dict[str, str]) -> None:
        """:meth:`finish`, then ``metadata.yaml``."""
        self.write_metadata(self.finish(), custom_data)

    def write_metadata(
        self, entries: list[TopicEntry], custom_data: dict[str, str], file_name: str | None = None
    ) -> None:
        write_metadata(self.path, file_name or self.file.name, entries, self.start_ns or 0, self.end_ns, custom_data)
