"""Batches: the step records and joint commands of the sims one process serves, in one message per round.

A sim process stepping several envs (``pher_sim_node`` with ``batch_sim_ids``, see docs/topics.md) publishes,
per lockstep round, one ``std_msgs/Float64MultiArray`` on ``/pher/<batch_id>/step_batch``: the step records
it produced in that round, each in the step record's own labelled segments (:mod:`pher_msgs_py.step`), every
label prefixed with the record's sim id and ``/``, the strides running over the whole message::

    fetch_push_0/episode  fetch_push_0/step  fetch_push_0/observation ... fetch_push_0/is_success
    fetch_push_1/episode  ...

A round holds, per env that moved, its new record, or, when its episode ended, the closing record and then
step 0 of the next episode; a republish after a timeout holds the waiting record again. The answer is one
message on ``/pher/<batch_id>/command_batch`` with, per sim, the joint command's segments
``<sim>/episode``, ``<sim>/step``, ``<sim>/action``. Each sim's lockstep is the per-sim protocol unchanged
(the same (episode, step) addressing, stale and early commands dropped per sim): a batch only shares one
DDS message between the sims of one process, which divides the messages per env step by the batch size.

Decoding splits a batch into per-sim records and validates each exactly as :meth:`StepRecord.from_msg` /
:meth:`JointCommand.from_msg` do; an error is re-raised as a :class:`ContractError` of ``StepBatch`` /
``CommandBatch`` whose field names the sim (``fetch_push_1/observation``). A batch is accepted or rejected
whole. The fast paths are in :mod:`pher_msgs_py.batch_codec`. Encoding returns the message's fields as a
:class:`~pher_msgs_py.labelled.LabelledArray` (:func:`pher_msgs_py.ros_messages.to_msg` makes the message).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, TypeVar

import numpy as np

from pher_msgs_py import labelled
from pher_msgs_py.command import JointCommand
from pher_msgs_py.errors import ContractError, Violation
from pher_msgs_py.labelled import Dimension, LabelledArray, Layout, MultiArray
from pher_msgs_py.step import SEGMENTS, SegmentSizes, StepRecord
from pher_msgs_py.topics import check_sim_id

STEP_BATCH = "StepBatch"
COMMAND_BATCH = "CommandBatch"
SEPARATOR = "/"
COMMAND_SEGMENTS = ("episode", "step", "action")

RecordT = TypeVar("RecordT")


def batch_label(sim_id: str, segment: str) -> str:
    """``("fetch_push_0", "step")`` → ``"fetch_push_0/step"``."""
    return f"{sim_id}{SEPARATOR}{segment}"


def _prefixed(record_type: str, entries: Sequence[tuple[str, LabelledArray]]) -> LabelledArray:
    if not entries:
        raise ContractError(record_type, "layout.dim", Violation.WRONG_SIZE, "a batch holds at least one record")
    segments: list[tuple[str, np.ndarray]] = []
    for sim_id, message in entries:
        try:
            check_sim_id(sim_id)
        except ValueError as error:
            raise ContractError(record_type, "sim_id", Violation.BAD_TYPE, str(error)) from None
        data = message.data
        segments.extend(
            (batch_label(sim_id, dim.label), data[dim.stride : dim.stride + dim.size]) for dim in message.layout.dim
        )
    return labelled.encode(segments)


def encode_steps(entries: Sequence[tuple[str, StepRecord]]) -> LabelledArray:
    """The ``StepBatch`` fields of ``(sim_id, record)`` pairs, in order (see the module docstring)."""
    return _prefixed(STEP_BATCH, [(sim_id, record.to_labelled()) for sim_id, record in entries])


def encode_commands(entries: Sequence[tuple[str, JointCommand]]) -> LabelledArray:
    """The ``CommandBatch`` fields of ``(sim_id, command)`` pairs, in order."""
    return _prefixed(COMMAND_BATCH, [(sim_id, command.to_labelled()) for sim_id, command in entries])


def split(message: MultiArray, record_type: str, names: Sequence[str]) -> list[tuple[str, LabelledArray]]:
    """Cut a batch into ``(sim_id, message)`` with each record's own (unprefixed) labels and strides.

    Checks the batch's layout: ``data_offset`` 0, at least one record, every record's labels ``<sim>/<name>``
    for ``names`` in order with one sim id, strides running from 0, ``data`` as long as the layout."""
    layout = message.layout
    if layout.data_offset != 0:
        raise ContractError(
            record_type, "layout.data_offset", Violation.BAD_LAYOUT, f"must be 0, got {layout.data_offset}"
        )
    dims = list(layout.dim)
    if not dims or len(dims) % len(names):
        raise ContractError(
            record_type, "layout.dim", Violation.WRONG_SIZE,
            f"has {len(dims)} dimensions, expected a positive multiple of {len(names)} ({', '.join(names)} per sim)",
        )  # fmt: skip
    data = np.asarray(labelled.values_of(message), dtype=np.float64)
    out: list[tuple[str, LabelledArray]] = []
    offset = 0
    for first in range(0, len(dims), len(names)):
        group = dims[first : first + len(names)]
        sim_id, _, _ = group[0].label.rpartition(SEPARATOR)
        if not sim_id:
            raise ContractError(
                record_type,
                group[0].label or "layout.dim",
                Violation.BAD_LAYOUT,
                f"must be '<sim_id>{SEPARATOR}{names[0]}'",
            )
        start = offset
        sub_dims = []
        for dim, name in zip(group, names, strict=True):
            expected = batch_label(sim_id, name)
            if dim.label != expected:
                raise ContractError(
                    record_type, dim.label or "layout.dim", Violation.BAD_LAYOUT, f"expected {expected!r}"
                )
            if dim.stride != offset:
                raise ContractError(
                    record_type, expected, Violation.BAD_LAYOUT, f"stride (offset) is {dim.stride}, expected {offset}"
                )
            sub_dims.append(Dimension(name, dim.size, offset - start))
            offset += dim.size
        if offset > data.size:
            break  # reported below, with the totals
        out.append((sim_id, LabelledArray(Layout(tuple(sub_dims)), data[start:offset])))
    if data.size != offset:
        raise ContractError(
            record_type, "data", Violation.WRONG_SIZE, f"has {data.size} values, the layout describes {offset}"
        )
    return out


def _decode(
    message: MultiArray,
    record_type: str,
    names: Sequence[str],
    known: Mapping[str, object] | None,
    decode_one: Callable[[str, LabelledArray], RecordT],
) -> list[tuple[str, RecordT]]:
    out = []
    for sim_id, sub in split(message, record_type, names):
        if known is not None and sim_id not in known:
            raise ContractError(
                record_type, batch_label(sim_id, names[0]), Violation.EXTRA_LABEL,
                f"names sim {sim_id!r}, which is not in this batch ({sorted(known)})",
            )  # fmt: skip
        try:
            out.append((sim_id, decode_one(sim_id, sub)))
        except ContractError as error:
            raise ContractError(record_type, batch_label(sim_id, error.field), error.violation, error.detail) from None
    return out


def decode_steps(message: MultiArray, sizes: Mapping[str, SegmentSizes] | None = None) -> list[tuple[str, StepRecord]]:
    """``(sim_id, record)`` pairs; ``sizes`` (the batch's sims, from their specs) pins sims and vector lengths."""
    return _decode(
        message, STEP_BATCH, SEGMENTS, sizes,
        lambda sim_id, sub: StepRecord.from_msg(sub, None if sizes is None else sizes[sim_id]),
    )  # fmt: skip


def decode_commands(
    message: MultiArray, action_sizes: Mapping[str, int] | None = None
) -> list[tuple[str, JointCommand]]:
    """``(sim_id, command)`` pairs; ``action_sizes`` pins the sims and their action lengths."""
    return _decode(
        message, COMMAND_BATCH, COMMAND_SEGMENTS, action_sizes,
        lambda sim_id, sub: JointCommand.from_msg(sub, None if action_sizes is None else action_sizes[sim_id]),
    )  # fmt: skip


def is_batch(message: Any) -> bool:
    """True when every label is prefixed (``<sim>/<segment>``): a step or command batch, not one record (an
    rclpy or a rosbags ``Float64MultiArray``)."""
    dims = message.layout.dim
    return bool(dims) and all(SEPARATOR in dim.label for dim in dims)
