"""Typed errors of the bag subpackage; each message names the file or split and what is wrong."""

from __future__ import annotations

from pathlib import Path


class BagError(Exception):
    """Base class: a bag (or one split of it) cannot be written or read."""


class SplitNotClosedError(BagError):
    """A split directory has no ``metadata.yaml``: its writer never closed it (recorder killed?)."""

    def __init__(self, split: Path) -> None:
        self.split = split
        super().__init__(
            f"{split.name}: not closed (recorder killed?): {split / 'metadata.yaml'} is missing; "
            f"`pher-bag reindex {split.parent}` recovers what it holds"
        )


class CorruptSplitError(BagError):
    """A closed split whose metadata or storage file cannot be read."""

    def __init__(self, split: Path, detail: str) -> None:
        self.split = split
        self.detail = detail
        super().__init__(
            f"{split.name}: corrupt or truncated: {detail}; `pher-bag reindex {split.parent}` recovers the intact part"
        )


class NotABagError(BagError):
    """A path that is neither a rosbag2 directory nor a directory of splits."""

    def __init__(self, path: Path, detail: str) -> None:
        self.path = path
        super().__init__(f"{path}: not a bag: {detail}")


class UnreadableMessageError(BagError):
    """CDR bytes that neither rosbags nor rclpy can turn into the named type."""

    def __init__(self, topic: str, msgtype: str, detail: str) -> None:
        self.topic = topic
        self.msgtype = msgtype
        super().__init__(f"{topic} [{msgtype}]: cannot deserialize: {detail}")
