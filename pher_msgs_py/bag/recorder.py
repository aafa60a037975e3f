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

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from rclpy.serialization import deserialize_message
from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import StoragePlugin, Writer
from std_msgs.msg import Float64MultiArray

from pher_msgs_py.bag.cdr import make_rosbags_readable, typestore
from pher_msgs_py.bag.errors import BagError
from pher_msgs_py.errors import ContractError
from pher_msgs_py.step import StepRecord
from pher_msgs_py.topics import sim_id_from_topic

BAG_VERSION: Literal[9] = 9
STEP_TYPE = "std_msgs/msg/Float64MultiArray"
SPLIT_PREFIX = "split_"


def split_name(index: int) -> str:
    return f"{SPLIT_PREFIX}{index:04d}"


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

    def __init__(self, directory: Path | str, policy: SplitPolicy | None = None) -> None:
        self.directory = Path(directory)
        self.policy = policy or SplitPolicy()
        if self.directory.exists() and any(self.directory.iterdir()):
            raise BagError(f"{self.directory}: exists and is not empty, not overwriting")
        self.directory.mkdir(parents=True, exist_ok=True)
        self.counters = RecorderCounters()
        self._next_index = 0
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
        data, reencoded = make_rosbags_readable(cdr, msgtype, topic)
        if reencoded:
            self.counters.reencoded[topic] = self.counters.reencoded.get(topic, 0) + 1
        t_ns = max(int(t_ns), self._last_t_ns + 1)
        self._last_t_ns = t_ns
        writer.write(connection, t_ns, data)
        split.messages[topic] = split.messages.get(topic, 0) + 1
        self.counters.messages[topic] = self.counters.messages.get(topic, 0) + 1
        split.payload_bytes += len(data)
        if msgtype == STEP_TYPE and is_step_topic(topic) and _closes_episode(data):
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
        self.counters.splits_closed += 1

    def close(self) -> None:
        """Close the open split (writing its metadata); idempotent."""
        if not self._closed:
            self._close_split()
            self._closed = True


def _closes_episode(cdr: bytes) -> bool:
    try:
        return StepRecord.from_msg(deserialize_message(cdr, Float64MultiArray)).done
    except ContractError:
        return False
