"""rosbag2 (MCAP, Jazzy typestore) recording and reading on ``rosbags``, without a ROS graph.

- :mod:`~pher_msgs_py.bag.recorder`: :class:`BagRecorderCore`, raw CDR → split bags
- :mod:`~pher_msgs_py.bag.reader`: :func:`open_bag_set`, split-by-split reading with typed errors
- :mod:`~pher_msgs_py.bag.cdr`: rclpy ↔ rosbags CDR compatibility
"""

from pher_msgs_py.bag.errors import (
    BagError,
    CorruptSplitError,
    NotABagError,
    SplitNotClosedError,
    UnreadableMessageError,
)
from pher_msgs_py.bag.reader import BagMessage, BagSet, SplitSummary, open_bag_set
from pher_msgs_py.bag.recorder import BagRecorderCore, RecorderCounters, SplitPolicy

__all__ = [
    "BagError",
    "BagMessage",
    "BagRecorderCore",
    "BagSet",
    "CorruptSplitError",
    "NotABagError",
    "RecorderCounters",
    "SplitNotClosedError",
    "SplitPolicy",
    "SplitSummary",
    "UnreadableMessageError",
    "open_bag_set",
]
