"""A real publisher process: one message, a pause, then a burst; prints how many it published.

    python -m tests.pher_msgs_py.burst_publisher TOPIC COUNT

Reliable, keep_last 10 (the command QoS): a reader slower than the burst loses messages. Each message's
``data[0]`` is its index, so a reader can tell exactly which ones it missed.
"""

from __future__ import annotations

import sys
import time

import rclpy
from std_msgs.msg import Float64MultiArray

from pher_msgs_py.ros_env import ensure_ros_isolation
from pher_msgs_py.topics import COMMAND_QOS


def main() -> None:
    topic, count = sys.argv[1], int(sys.argv[2])
    ensure_ros_isolation()
    rclpy.init()
    node = rclpy.create_node("pher_test_burst_publisher")
    publisher = node.create_publisher(Float64MultiArray, topic, COMMAND_QOS)
    deadline = time.monotonic() + 30
    while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(1.0)  # discovery settles both ways
    publisher.publish(Float64MultiArray(data=[0.0]))
    time.sleep(1.0)  # the first message is surely taken: the count starts there
    for index in range(1, count):
        publisher.publish(Float64MultiArray(data=[float(index)] + [0.5] * 30))
    print(f"published {count}", flush=True)
    end = time.monotonic() + 3.0
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
