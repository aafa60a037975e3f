"""Command-line tools on rclpy and rosbags, in the manner of ``ros2 topic`` and ``ros2 bag``.

- ``pher-topic`` (:mod:`.topic`): ``list``, ``echo``, ``hz``, ``info``
- ``pher-record`` (:mod:`.record`): record the stack's topics into split rosbag2 (MCAP) bags
- ``pher-bag`` (:mod:`.bag`): ``info`` and ``episodes`` of a recorded directory

See docs/tools.md.
"""
