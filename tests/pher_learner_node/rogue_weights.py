"""A rogue on the stack's domain: publishes one weights payload on /pher/policy/weights and waits.

    python -m tests.pher_learner_node.rogue_weights VERSION SEED KEY_OR_EMPTY [GO_FILE]

The payload is a validly built actor (``trained_payload``), signed with KEY (or unsigned when empty),
with the metadata of a new evaluation round, so that if it were loaded the policy's actions would change.
With GO_FILE it starts (imports, joins the domain, builds the payload) and publishes once that file exists,
so a test can start it early and choose the moment.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import rclpy
from std_msgs.msg import UInt8MultiArray

from pher_msgs_py.qos_profiles import LATCHED_QOS
from pher_msgs_py.ros_env import ensure_ros_isolation
from pher_msgs_py.ros_messages import to_msg
from pher_msgs_py.topics import POLICY_WEIGHTS_TOPIC
from tests.pher_learner_node.policy.test_core import trained_payload


def main() -> int:
    version, seed, key = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3].encode()
    go = Path(sys.argv[4]) if len(sys.argv) > 4 else None
    ensure_ros_isolation()
    rclpy.init()
    node = rclpy.create_node("rogue_weights")
    publisher = node.create_publisher(UInt8MultiArray, POLICY_WEIGHTS_TOPIC, LATCHED_QOS)
    message = to_msg(trained_payload(version, seed=seed, eval_round=9, eval_episodes=3), key or None)
    print("ready", flush=True)
    while go is not None and not go.exists():
        time.sleep(0.05)
    publisher.publish(message)
    print("published", flush=True)
    try:
        while True:
            time.sleep(0.2)  # stay: the payload is latched (transient local) while this writer lives
    except KeyboardInterrupt:
        pass
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
