#!/usr/bin/env python3
"""pher-bag info|episodes|reindex DIR: inspect a recorded directory (see docs/tools.md).

A thin wrapper over :func:`pher_learner_node.learner.bag_cli.main`, runnable from a checkout without installing.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pher_learner_node.learner.bag_cli import main

if __name__ == "__main__":
    sys.exit(main())
