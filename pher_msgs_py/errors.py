"""Typed errors of the message contract."""

from __future__ import annotations

from enum import Enum


class Violation(Enum):
    """What kind of contract violation a :class:`ContractError` reports.

    Consumers count rejected messages per kind (for example the sim node's diagnostics), so the kind is
    part of the error, not only of its text.
    """

    MISSING_LABEL = "missing_label"
    EXTRA_LABEL = "extra_label"
    WRONG_SIZE = "wrong_size"
    BAD_LAYOUT = "bad_layout"
    NON_INTEGER = "non_integer"
    NON_FINITE = "non_finite"
    OUT_OF_RANGE = "out_of_range"
    BAD_FLAG = "bad_flag"
    BAD_JSON = "bad_json"
    VERSION_MISMATCH = "version_mismatch"
    CHECKSUM = "checksum"
    BAD_TYPE = "bad_type"
    SIGNATURE = "signature"


class ContractError(ValueError):
    """A message does not satisfy the contract.

    ``record`` names the record type (``StepRecord``, ``JointCommand``, …), ``field`` the segment, label
    or key at fault, and ``violation`` the kind of problem. The message says all three in words.
    """

    def __init__(self, record: str, field: str, violation: Violation, detail: str) -> None:
        self.record = record
        self.field = field
        self.violation = violation
        self.detail = detail
        super().__init__(f"{record}.{field}: {violation.value}: {detail}")
