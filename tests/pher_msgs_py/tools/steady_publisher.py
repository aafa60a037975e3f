"""A real publisher process for the recorder's loss-bound test: ``[index, wall time]`` at a fixed rate, forever.

    python -m tests.pher_msgs_py.tools.steady_publisher TOPIC RATE_HZ

Reliable, keep_last 100 (the step QoS). Stops on SIGINT/SIGTERM.
"""

from __future__ import annotations

import signal
import sys
import time

import rclpy
from std_msgs.msg import Float64MultiArray

from pher_msgs_py.qos_profiles import STEP_QOS
from pher_msgs_py.ros_env import ensure_ros_isolation


def main() -> None:
    topic, rate = sys.argv[1], float(sys.argv[2])
    ensure_ros_isolation()
    rclpy.init()
    node = rclpy.create_node("pher_test_steady_publisher")
    publisher = node.create_publisher(Float64MultiArray, topic, STEP_QOS)
    stop: list[int] = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    index, start = 0, time.monotonic()
    while not stop:
        publisher.publish(Float64MultiArray(data=[float(index), time.time()]))
        index += 1
        time.sleep(max(0.0, start + index / rate - time.monotonic()))
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
