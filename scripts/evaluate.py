#!/usr/bin/env python3
"""Evaluate a policy file (ONNX or checkpoint) over ROS: sims + the standalone policy node, no learner.

See docs/deploy.md and ``python scripts/evaluate.py --help``.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pher_learner_node.policy.evaluate import main

if __name__ == "__main__":
    sys.exit(main())
