#!/usr/bin/env python3
"""The one command a user runs: N training sims, an eval sim, the policy and the learner as processes.

Placeholder until issue 5 lands: it says what it will do and exits non-zero.
"""

from __future__ import annotations

import sys


def main() -> int:
    print(
        "run_stack: not built yet. It will start the training sims, the eval sim, the policy node and the "
        "learner node as separate ROS 2 processes and train FetchPush-v4 with PHER.",
        file=sys.stderr,
    )
    return 2


if __name__ == "__main__":
    sys.exit(main())
