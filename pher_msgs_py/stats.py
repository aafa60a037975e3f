"""Learner and policy statistics as labelled ``std_msgs/Float64MultiArray`` (one scalar per label).

Counters are exact integers (float64, exact up to 2**53). Rates and means are floats and may be NaN
when not measured yet (e.g. ``test_success`` before the first evaluation); inf is never allowed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import ClassVar, Self

import numpy as np

from pher_msgs_py import labelled
from pher_msgs_py.errors import ContractError, Violation
from pher_msgs_py.labelled import LabelledArray, MultiArray


class _ScalarRecord:
    """Shared codec: every dataclass field is one size-1 segment, ints exact, floats NaN-able."""

    RECORD: ClassVar[str]
    INTEGER_FIELDS: ClassVar[tuple[str, ...]]

    def _validate(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            if f.name in self.INTEGER_FIELDS:
                labelled.check_integer_field(self.RECORD, f.name, value)
            elif isinstance(value, bool) or not isinstance(value, int | float) or math.isinf(value):
                raise ContractError(
                    self.RECORD, f.name, Violation.NON_FINITE, f"must be a finite float or NaN, got {value!r}"
                )

    def to_labelled(self) -> LabelledArray:
        """The ``Float64MultiArray`` fields (:func:`pher_msgs_py.ros_messages.to_msg` makes the message)."""
        return labelled.encode([(f.name, [getattr(self, f.name)]) for f in fields(self)])  # type: ignore[arg-type]

    @classmethod
    def from_msg(cls, message: MultiArray) -> Self:
        names = [f.name for f in fields(cls)]  # type: ignore[arg-type]
        segments = labelled.decode(message, cls.RECORD, [(name, 1) for name in names])
        values: dict[str, int | float] = {}
        for name in names:
            value = float(segments[name][0])
            if name in cls.INTEGER_FIELDS:
                values[name] = labelled.integer_value(cls.RECORD, name, value)
            else:
                if math.isinf(value):
                    raise ContractError(cls.RECORD, name, Violation.NON_FINITE, "is inf")
                values[name] = value
        return cls(**values)

    def equals(self, other: object) -> bool:
        return type(self) is type(other) and all(
            np.float64(getattr(self, f.name)).tobytes() == np.float64(getattr(other, f.name)).tobytes()
            for f in fields(self)  # type: ignore[arg-type]
        )


@dataclass(frozen=True)
class LearnerStats(_ScalarRecord):
    """What the learner reports on ``/pher/learner/stats``."""

    RECORD: ClassVar[str] = "LearnerStats"
    INTEGER_FIELDS: ClassVar[tuple[str, ...]] = (
        "updates",
        "env_steps",
        "episodes_stored",
        "transitions_stored",
        "epoch",
        "test_episodes",
        "dropped_incomplete",
        "dropped_out_of_order",
        "dropped_duplicate",
        "dropped_malformed",
        "weights_version",
    )

    updates: int = 0
    env_steps: int = 0
    episodes_stored: int = 0
    transitions_stored: int = 0
    buffer_fill: float = 0.0
    mean_abs_td: float = math.nan
    mean_q: float = math.nan
    epoch: int = 0
    test_success: float = math.nan
    test_episodes: int = 0
    dropped_incomplete: int = 0
    dropped_out_of_order: int = 0
    dropped_duplicate: int = 0
    dropped_malformed: int = 0
    weights_version: int = 0
    updates_per_s: float = math.nan
    wall_s: float = 0.0

    def __post_init__(self) -> None:
        self._validate()

    @property
    def dropped_episodes(self) -> int:
        return self.dropped_incomplete + self.dropped_out_of_order + self.dropped_duplicate + self.dropped_malformed


@dataclass(frozen=True)
class PolicyStats(_ScalarRecord):
    """What the policy reports on ``/pher/policy/stats``: its latency and weight loading."""

    RECORD: ClassVar[str] = "PolicyStats"
    INTEGER_FIELDS: ClassVar[tuple[str, ...]] = (
        "commands_sent",
        "weights_version",
        "weights_loaded",
        "weights_rejected",
        "batches",
    )

    commands_sent: int = 0
    weights_version: int = 0
    weights_loaded: int = 0
    weights_rejected: int = 0
    batches: int = 0
    mean_batch_size: float = math.nan
    latency_mean_ms: float = math.nan
    latency_p99_ms: float = math.nan

    def __post_init__(self) -> None:
        self._validate()


HOSTS_RECORD = "HostCounts"


def host_counts_to_labelled(counts: Mapping[str, int]) -> LabelledArray:
    """``{host: episodes}`` → one size-1 segment per host (label = host label, value an exact integer)."""
    for host, value in counts.items():
        labelled.check_integer_field(HOSTS_RECORD, host, value)
    return labelled.encode([(host, [float(n)]) for host, n in sorted(counts.items())])


def host_counts_from_msg(message: MultiArray) -> dict[str, int]:
    """Inverse of :func:`host_counts_to_labelled`; raises ContractError for a segment that is not one integer."""
    counts: dict[str, int] = {}
    data = list(message.data)
    if len(data) != len(message.layout.dim):
        raise ContractError(HOSTS_RECORD, "layout.dim", Violation.WRONG_SIZE, "needs one value per host")
    for i, dim in enumerate(message.layout.dim):
        if dim.size != 1 or dim.stride != i:
            raise ContractError(HOSTS_RECORD, dim.label, Violation.BAD_LAYOUT, "each host is one value")
        counts[dim.label] = labelled.integer_value(HOSTS_RECORD, dim.label, float(data[i]))
    return counts
