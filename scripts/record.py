#!/usr/bin/env python3
"""pher-record DIR: record the stack into split rosbag2 (MCAP) bags (see docs/tools.md).

A thin wrapper over :func:`pher_msgs_py.tools.record.main`, runnable from a checkout without installing.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pher_msgs_py.tools.record import main

if __name__ == "__main__":
    sys.exit(main())
