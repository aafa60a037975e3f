#!/usr/bin/env python3
"""The one command a user runs: N training sims, an eval sim, the policy and the learner as ROS 2 processes.

    python scripts/run_stack.py                                  # FetchPush-v4 with pher (config/stack.yaml)
    python scripts/run_stack.py --env FetchReach-v4 --epochs 5   # quick demo
    python scripts/run_stack.py --help                           # every option

See docs/stack.md and pher_learner_node/stack/cli.py.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pher_learner_node.stack.cli import main

if __name__ == "__main__":
    sys.exit(main())
