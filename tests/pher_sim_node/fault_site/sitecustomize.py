"""Fault injection for sim processes that a test does not start itself (run_stack's children).

A test puts this folder on ``PYTHONPATH`` and sets ``PHER_TEST_FAULT`` (see ``tests/pher_sim_node/faults.py``):
every ``python -m pher_sim_node`` process of the tree then installs the fault at start-up, before the node
makes its envs. Any other process (the learner, the policy, run_stack itself) is left as it is.
"""

import os
import sys

if os.environ.get("PHER_TEST_FAULT") and sys.orig_argv[1:3] == ["-m", "pher_sim_node"]:
    from tests.pher_sim_node.faults import install

    install(os.environ["PHER_TEST_FAULT"])
