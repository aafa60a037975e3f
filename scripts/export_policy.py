#!/usr/bin/env python3
"""Export a training checkpoint as an ONNX policy file plus its JSON sidecar (same as ``pher-export``).

See docs/deploy.md and ``python scripts/export_policy.py --help``.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pher_learner_node.policy.export import main

if __name__ == "__main__":
    sys.exit(main())
