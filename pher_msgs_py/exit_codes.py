"""The process exit codes every PHER entry point and node uses, and the one rule the supervisor builds on them.

* :attr:`ExitCode.OK` (0): the work is done, or the process was asked to stop (SIGINT/SIGTERM) and did.
* :attr:`ExitCode.FAILURE` (1): a runtime failure (a worker thread died, an env could not reset, an
  unexpected exception). A supervisor may respawn a child that ends so.
* :attr:`ExitCode.CONFIG_ERROR` (2): bad input from the user (a parameter out of range or of the wrong type,
  an unsupported env id, a missing or malformed file). The process printed one line naming what is wrong and
  started nothing. A respawn would fail the same way, so the run_stack supervisor never respawns a child that
  exits with it and stops the run instead (:mod:`pher_learner_node.stack.supervisor`).

The codes live in the message package so that the sim node, the learner package and the command-line tools all
read them from one place.
"""

from __future__ import annotations

from enum import IntEnum


class ExitCode(IntEnum):
    """A process's exit status; an ``int``, so ``sys.exit(ExitCode.CONFIG_ERROR)`` and ``return code`` work."""

    OK = 0
    FAILURE = 1
    CONFIG_ERROR = 2
