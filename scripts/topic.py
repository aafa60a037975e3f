#!/usr/bin/env python3
"""pher-topic: list, echo, hz, info on rclpy (see docs/tools.md).

A thin wrapper over :func:`pher_msgs_py.tools.topic.main`, runnable from a checkout without installing.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pher_msgs_py.tools.topic import main

if __name__ == "__main__":
    sys.exit(main())
