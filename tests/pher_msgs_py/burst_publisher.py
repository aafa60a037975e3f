"""A real publisher process: one message, a pause, then a burst; prints how many it published.

    python -m tests.pher_msgs_py.burst_publisher TOPIC COUNT

Reliable, keep_last 10 (the command QoS): a reader slower than the burst loses messages. Each message's
``data[0]`` is its index, so a reader can tell exactly which ones it missed. The burst starts once the reader
has acknowledged taking message 0 on ``TOPIC + "_ack"`` (latched), so the count starts there.
"""

from __future__ import annotations

import sys

import rclpy
from rclpy.duration import Duration
from std_msgs.msg import Empty, Float64MultiArray

from pher_msgs_py.qos_profiles import COMMAND_QOS, LATCHED_QOS
from pher_msgs_py.ros_env import ensure_ros_isolation
from tests.harness.waiting import poll


def main() -> None:
    topic, count = sys.argv[1], int(sys.argv[2])
    ensure_ros_isolation()
    rclpy.init()
    node = rclpy.create_node("pher_test_burst_publisher")
    publisher = node.create_publisher(Float64MultiArray, topic, COMMAND_QOS)
    acknowledged: list[Empty] = []
    node.create_subscription(Empty, topic + "_ack", acknowledged.append, LATCHED_QOS)
    step = lambda: rclpy.spin_once(node, timeout_sec=0.05)  # noqa: E731
    if not poll(lambda: publisher.get_subscription_count() > 0, 30.0, step):
        sys.exit("no reader matched")
    publisher.publish(Float64MultiArray(data=[0.0]))  # reliable, to a matched reader: delivered
    if not poll(lambda: acknowledged, 30.0, step):
        sys.exit("the reader never acknowledged message 0")
    for index in range(1, count):
        publisher.publish(Float64MultiArray(data=[float(index)] + [0.5] * 30))
    print(f"published {count}", flush=True)
    if not publisher.wait_for_all_acked(Duration(seconds=30)):  # the reader has every message still in history
        sys.exit("the reader never acknowledged the burst's end")
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
