"""What one input to a :class:`~pher_sim_node.core.SimCore` did: rejections, outcomes, counters, env failures.

A command is applied, accepted (free-running), rejected (one :class:`Reject` counter each), or answered by a
republish; an env that fails on a step abandons its episode (``ABANDONED``), and one that cannot reset raises
:class:`EnvResetError`. The rules are in :mod:`pher_sim_node.core`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

from pher_msgs_py import ContractError, StepRecord, Violation

ENV_FAILURES_KEY = "env_failures"
"""The ``/diagnostics`` key of :attr:`Counters.env_failures` (read by run_stack's monitor)."""


class Reject(Enum):
    """Why a command was not applied (one counter each)."""

    STALE = "stale"
    EARLY = "early"
    DUPLICATE = "duplicate"
    WRONG_SIZE = "wrong_size"
    NON_FINITE = "non_finite"
    OUT_OF_RANGE = "out_of_range"
    MALFORMED = "malformed"


class OutcomeKind(Enum):
    APPLIED = "applied"
    """The env was stepped (lockstep command, free-running tick, or timeout truncation)."""
    ACCEPTED = "accepted"
    """Free-running: the action is now held for the next tick."""
    REJECTED = "rejected"
    REPUBLISHED = "republished"
    ABANDONED = "abandoned"
    """The env failed on this step: the episode was abandoned and the next one started (see module docstring)."""


PROGRESS = frozenset({OutcomeKind.APPLIED, OutcomeKind.ABANDONED})
"""Outcomes after which the sim is at a new step (its step timeout restarts)."""


class EnvResetError(RuntimeError):
    """The env failed at a reset, so no episode can start: the sim must end (a supervisor respawns it)."""


@dataclass(frozen=True)
class Outcome:
    """Result of one input: what happened, and the records to publish, in order."""

    kind: OutcomeKind
    records: tuple[StepRecord, ...] = ()
    reject: Reject | None = None
    detail: str = ""


_VIOLATION_REJECT = {
    Violation.WRONG_SIZE: Reject.WRONG_SIZE,
    Violation.NON_FINITE: Reject.NON_FINITE,
}


def reject_of(error: ContractError) -> Reject:
    """Map a decoding error onto a counter (an out-of-range *action* is OUT_OF_RANGE, a negative id MALFORMED)."""
    if error.violation is Violation.OUT_OF_RANGE and error.field == "action":
        return Reject.OUT_OF_RANGE
    return _VIOLATION_REJECT.get(error.violation, Reject.MALFORMED)


@dataclass
class Counters:
    """Monotone counters, published on /diagnostics."""

    applied: int = 0
    accepted: int = 0
    episodes: int = 0
    timeouts: int = 0
    republished: int = 0
    timeout_truncations: int = 0
    resets_requested: int = 0
    env_failures: int = 0
    """Steps on which the env raised or produced a non-finite record; each abandoned its episode."""
    rejected: dict[Reject, int] = field(default_factory=lambda: dict.fromkeys(Reject, 0))
    physics_cpu_s: float = 0.0
    """Thread CPU time spent in ``env.step`` and ``env.reset`` (``time.thread_time``), so that a benchmark can
    subtract the physics from the process's CPU over the same steps. Not a count: not in :meth:`as_dict`."""

    def as_dict(self) -> dict[str, int]:
        values = {
            "commands_applied": self.applied,
            "commands_accepted": self.accepted,
            "episodes_started": self.episodes,
            "timeouts": self.timeouts,
            "republished": self.republished,
            "timeout_truncations": self.timeout_truncations,
            "resets_requested": self.resets_requested,
            ENV_FAILURES_KEY: self.env_failures,
        }
        values.update({f"rejected_{kind.value}": count for kind, count in self.rejected.items()})
        values["rejected_total"] = sum(self.rejected.values())
        return values
