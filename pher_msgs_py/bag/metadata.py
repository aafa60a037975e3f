"""``metadata.yaml`` of one split (rosbag2 bag format version 9), written atomically.

Written by the recorder when it closes a split and by ``pher-bag reindex`` for a recovered one, from
the same :class:`TopicEntry` list, so both look the same to rosbags and to ``ros2 bag``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import yaml

BAG_VERSION = 9


@dataclass(frozen=True)
class TopicEntry:
    """One topic of a split: name, type, offered QoS (rosbag2 YAML text), RIHS01 type hash, message count."""

    topic: str
    msgtype: str
    offered_qos: str
    digest: str
    count: int

    def counted(self, more: int) -> TopicEntry:
        return replace(self, count=self.count + more)


def metadata_document(
    file_name: str, topics: list[TopicEntry], start_ns: int, end_ns: int, custom_data: dict[str, str]
) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` document; ``end_ns`` is the last message's timestamp."""
    count = sum(t.count for t in topics)
    duration = max(0, end_ns - start_ns) if count else 0
    start = start_ns if count else 0
    return {
        "rosbag2_bagfile_information": {
            "version": BAG_VERSION,
            "storage_identifier": "mcap",
            "relative_file_paths": [file_name],
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.topic,
                        "type": t.msgtype,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": yaml.safe_load(t.offered_qos) or [],
                        "type_description_hash": t.digest,
                    },
                    "message_count": t.count,
                }
                for t in topics
            ],
            "compression_format": "",
            "compression_mode": "",
            "files": [
                {
                    "path": file_name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": count,
                }
            ],
            "custom_data": dict(custom_data) or None,
            "ros_distro": "jazzy",
        }
    }


def write_metadata(
    split: Path, file_name: str, topics: list[TopicEntry], start_ns: int, end_ns: int, custom_data: dict[str, str]
) -> None:
    """Write ``split/metadata.yaml`` (tmp file + rename: it appears whole or not at all)."""
    document = metadata_document(file_name, topics, start_ns, end_ns, custom_data)
    temporary = split / "metadata.yaml.tmp"
    temporary.write_text(yaml.safe_dump(document, sort_keys=False))
    temporary.replace(split / "metadata.yaml")
