"""Reading a recorded directory of splits (or one plain rosbag2 bag), split by split, failing per split.

:func:`open_bag_set` accepts either a single rosbag2 directory (it holds ``metadata.yaml``) or a
directory of ``split_NNNN`` bags as :class:`~pher_msgs_py.bag.recorder.BagRecorderCore` writes them.
Every split is checked on its own:

- no ``metadata.yaml`` → :class:`SplitNotClosedError` ("split_0003: not closed (recorder killed?)")
- unreadable metadata or storage, or an error while reading its messages → :class:`CorruptSplitError`

Both messages say that ``pher-bag reindex DIR`` recovers the intact part (:mod:`pher_msgs_py.bag.reindex`).

A bad split is reported in :attr:`BagSet.problems` and skipped; the other splits still load.
Messages are read one split at a time, fully, before any is yielded, so a split that breaks halfway
contributes nothing rather than half an episode stream.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from rosbags.rosbag2 import Reader

from pher_msgs_py.bag.errors import BagError, CorruptSplitError, NotABagError, SplitNotClosedError
from pher_msgs_py.bag.recorder import CHECKSUM_FILE, SPLIT_PREFIX, file_checksum


@dataclass(frozen=True)
class TopicSummary:
    topic: str
    msgtype: str
    count: int


@dataclass(frozen=True)
class SplitSummary:
    """What a closed split's metadata says."""

    path: Path
    start_ns: int
    end_ns: int
    message_count: int
    topics: tuple[TopicSummary, ...]
    custom_data: dict[str, str]
    storage_files: tuple[Path, ...]

    @property
    def duration_ns(self) -> int:
        return max(0, self.end_ns - self.start_ns)


@dataclass(frozen=True)
class BagMessage:
    """One stored message: raw CDR bytes at its timestamp."""

    split: Path
    topic: str
    msgtype: str
    t_ns: int
    cdr: bytes


@dataclass
class BagSet:
    """The readable splits of a bag directory, in order, and the problems of the others."""

    path: Path
    splits: list[SplitSummary] = field(default_factory=list)
    problems: list[BagError] = field(default_factory=list)

    def messages(self, topics: set[str] | None = None) -> Iterator[BagMessage]:
        """Messages of every good split, split by split, each in timestamp order.

        A split that fails while being read is added to :attr:`problems` and yields nothing.
        """
        for split in self.splits:
            try:
                batch = list(_read_split(split.path, topics))
            except BagError as error:
                self.problems.append(error)
                continue
            yield from batch


def candidate_splits(path: Path) -> list[Path]:
    if not path.exists():
        raise NotABagError(path, "does not exist")
    if not path.is_dir():
        raise NotABagError(path, "is a file; pass the bag directory")
    if (path / "metadata.yaml").exists() or any(path.glob("*.mcap")) or any(path.glob("*.db3")):
        return [path]
    splits = sorted(p for p in path.iterdir() if p.is_dir() and p.name.startswith(SPLIT_PREFIX))
    if not splits:
        raise NotABagError(path, f"holds neither metadata.yaml nor {SPLIT_PREFIX}NNNN/ directories")
    return splits


def summarize_split(split: Path) -> SplitSummary:
    """Open one split's metadata and storage; raise a typed error naming the split."""
    metadata_path = split / "metadata.yaml"
    if not metadata_path.exists():
        raise SplitNotClosedError(split)
    try:
        raw = yaml.safe_load(metadata_path.read_text())
        info = raw["rosbag2_bagfile_information"]
        custom = {str(k): str(v) for k, v in (info.get("custom_data") or {}).items()}
        files = tuple(split / str(p) for p in info["relative_file_paths"])
    except (OSError, yaml.YAMLError, KeyError, TypeError, AttributeError) as error:
        raise CorruptSplitError(
            split, f"{metadata_path}: unreadable metadata ({type(error).__name__}: {error})"
        ) from None
    for file in files:
        if not file.exists():
            raise CorruptSplitError(split, f"{file}: storage file listed in metadata.yaml is missing")
    _verify_checksums(split)
    try:
        with Reader(split) as reader:
            topics = tuple(
                TopicSummary(name, info_.msgtype or "?", info_.msgcount)
                for name, info_ in sorted(reader.topics.items())
            )
            count = reader.message_count
            # rosbags' end_time is exclusive (last timestamp + 1)
            start, end = (reader.start_time, reader.end_time - 1) if count else (0, 0)
    except Exception as error:  # rosbags raises ReaderError, but also struct/zstd/mcap errors on damaged files
        raise CorruptSplitError(split, f"{_files_text(files)}: {type(error).__name__}: {error}") from None
    return SplitSummary(split, start, end, count, topics, custom, files)


def _verify_checksums(split: Path) -> None:
    """Compare each storage file with the size and CRC32 the recorder wrote on closing, if it did."""
    checksum_path = split / CHECKSUM_FILE
    if not checksum_path.exists():
        return  # a bag from another recorder: nothing to compare with
    try:
        entries = yaml.safe_load(checksum_path.read_text())["files"]
        expected = {str(name): (int(e["bytes"]), int(e["crc32"])) for name, e in entries.items()}
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError, AttributeError) as error:
        raise CorruptSplitError(split, f"{checksum_path}: unreadable ({type(error).__name__}: {error})") from None
    for name, (size, crc) in expected.items():
        file = split / name
        if not file.exists():
            raise CorruptSplitError(split, f"{file}: missing (listed in {CHECKSUM_FILE})")
        actual_size, actual_crc = file_checksum(file)
        if actual_size != size:
            raise CorruptSplitError(
                split, f"{file}: truncated or extended: {actual_size} bytes, the recorder closed it at {size}"
            )
        if actual_crc != crc:
            raise CorruptSplitError(
                split, f"{file}: CRC32 {actual_crc:08x} differs from {crc:08x} written on closing (corrupted)"
            )


def _files_text(files: tuple[Path, ...]) -> str:
    return ", ".join(str(f) for f in files) or "(no storage file)"


def _read_split(split: Path, topics: set[str] | None) -> Iterator[BagMessage]:
    try:
        with Reader(split) as reader:
            connections = [c for c in reader.connections if topics is None or c.topic in topics]
            if topics is not None and not connections:
                return
            for connection, t_ns, raw in reader.messages(connections=connections):
                yield BagMessage(split, connection.topic, connection.msgtype, t_ns, bytes(raw))
    except Exception as error:
        files = tuple(sorted(split.glob("*.mcap")))
        raise CorruptSplitError(split, f"{_files_text(files)}: {type(error).__name__}: {error}") from None


def open_bag_set(path: Path | str) -> BagSet:
    """Summarize every split of ``path``; bad splits go to ``problems`` (raises only if ``path`` is no bag)."""
    bag_set = BagSet(Path(path))
    for split in candidate_splits(bag_set.path):
        try:
            bag_set.splits.append(summarize_split(split))
        except BagError as error:
            bag_set.problems.append(error)
    return bag_set
