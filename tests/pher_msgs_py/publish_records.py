"""A real publisher process: publishes every sample record on /pher_test/<name>, latched, until killed."""

from __future__ import annotations

import rclpy
from rclpy.executors import ExternalShutdownException

from pher_msgs_py.qos_profiles import LATCHED_QOS
from pher_msgs_py.ros_env import ensure_ros_isolation
from pher_msgs_py.ros_messages import to_msg
from tests.pher_msgs_py.record_samples import samples


def main() -> None:
    ensure_ros_isolation()
    rclpy.init()
    node = rclpy.create_node("pher_test_record_publisher")
    publishers = []
    for name, record in samples().items():
        message = to_msg(record)  # type: ignore[attr-defined]
        publisher = node.create_publisher(type(message), f"/pher_test/{name}", LATCHED_QOS)
        publisher.publish(message)
        publishers.append(publisher)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
