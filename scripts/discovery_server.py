#!/usr/bin/env python3
"""The Fast DDS discovery server of the venv (see docs/scale_out.md).

A thin wrapper over :func:`pher_msgs_py.tools.discovery_server.main`, runnable from a checkout without installing.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pher_msgs_py.tools.discovery_server import main

if __name__ == "__main__":
    sys.exit(main())
