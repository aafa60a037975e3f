"""StepBatch / CommandBatch: the reference codec round-trips and rejects precisely; the fast codecs agree with it."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float64MultiArray

from pher_msgs_py import ContractError, EnvSpec, JointCommand, SegmentSizes, StepRecord, Violation, batch
from pher_msgs_py.batch_codec import RawCommandBatchCodec, RawStepBatchCodec
from pher_msgs_py.ros_messages import to_msg
from pher_msgs_py.topics import command_batch_topic, step_batch_topic

SIZES = SegmentSizes(observation=5, goal=3, action=4)
SIMS = ("fetch_push_0", "fetch_push_1", "fetch_push_2")


def record(rng: np.random.Generator, episode: int = 3, step: int = 7, done: bool = False) -> StepRecord:
    return StepRecord(episode, step, rng.normal(size=5), rng.normal(size=3), rng.normal(size=3),
                      rng.uniform(-1, 1, 4), float(rng.normal()), False, done, bool(rng.integers(2)))  # fmt: skip


def same(a: StepRecord, b: StepRecord) -> bool:
    return a.equals(b)


def test_step_batch_round_trips_and_is_self_describing() -> None:
    rng = np.random.default_rng(0)
    entries = [(SIMS[0], record(rng)), (SIMS[1], record(rng, 4, 49, done=True)), (SIMS[1], record(rng, 5, 0))]
    message = to_msg(batch.encode_steps(entries))
    labels = [d.label for d in message.layout.dim]
    assert labels[:2] == ["fetch_push_0/episode", "fetch_push_0/step"] and labels[-1] == "fetch_push_1/is_success"
    assert [d.stride for d in message.layout.dim][10] == 2 + 5 + 3 + 3 + 4 + 4  # strides run over the whole batch
    decoded = batch.decode_steps(deserialize_message(serialize_message(message), Float64MultiArray),
                                 dict.fromkeys(SIMS, SIZES))  # fmt: skip
    assert [s for s, _ in decoded] == [SIMS[0], SIMS[1], SIMS[1]]
    assert all(same(a, b) for (_, a), (_, b) in zip(entries, decoded, strict=True))
    assert batch.is_batch(message) and not batch.is_batch(to_msg(entries[0][1]))


def test_a_bad_record_is_named_by_its_sim_and_field() -> None:
    rng = np.random.default_rng(1)
    message = to_msg(batch.encode_steps([(SIMS[0], record(rng)), (SIMS[1], record(rng))]))
    values = np.asarray(message.data)
    values[21 + 2] = np.nan  # the second record's observation[0] (a record is 21 values)
    message.data = values.tolist()
    with pytest.raises(ContractError) as error:
        batch.decode_steps(message)
    assert (error.value.record, error.value.field, error.value.violation) == (
        batch.STEP_BATCH, "fetch_push_1/observation", Violation.NON_FINITE)  # fmt: skip


def test_layout_errors_unknown_sims_and_wrong_sizes_are_rejected() -> None:
    rng = np.random.default_rng(2)
    good = to_msg(batch.encode_steps([(SIMS[0], record(rng)), (SIMS[1], record(rng))]))
    with pytest.raises(ContractError, match="not in this batch"):
        batch.decode_steps(good, {SIMS[0]: SIZES})
    with pytest.raises(ContractError, match="wrong_size"):
        batch.decode_steps(good, {SIMS[0]: SIZES, SIMS[1]: SegmentSizes(6, 3, 4)})
    mixed = to_msg(batch.encode_steps([(SIMS[0], record(rng))]))
    mixed.layout.dim[3].label = "fetch_push_1/achieved_goal"  # one record naming two sims
    with pytest.raises(ContractError, match="expected 'fetch_push_0/achieved_goal'"):
        batch.decode_steps(mixed)
    plain = to_msg(record(rng))  # a StepRecord is no batch
    with pytest.raises(ContractError, match="must be '<sim_id>/episode'"):
        batch.decode_steps(plain)
    short = to_msg(batch.encode_steps([(SIMS[0], record(rng))]))
    short.data = list(short.data)[:-1]
    with pytest.raises(ContractError, match="the layout describes"):
        batch.decode_steps(short)
    with pytest.raises(ContractError, match="at least one record"):
        to_msg(batch.encode_steps([]))
    with pytest.raises(ContractError, match="sim_id"):
        to_msg(batch.encode_steps([("Bad-Id", record(rng))]))


def test_command_batch_round_trips_and_rejects() -> None:
    commands = [
        (SIMS[2], JointCommand(1, 2, np.array([0.1, -0.2, 0.3, 1.0]))),
        (SIMS[0], JointCommand(7, 0, np.zeros(4))),
    ]
    decoded = batch.decode_commands(to_msg(batch.encode_commands(commands)), dict.fromkeys(SIMS, 4))
    assert [(s, c.episode, c.step, c.action.tolist()) for s, c in decoded] == [
        (s, c.episode, c.step, c.action.tolist()) for s, c in commands]  # fmt: skip
    with pytest.raises(ContractError) as error:
        batch.decode_commands(to_msg(batch.encode_commands(commands)), dict.fromkeys(SIMS, 3))
    assert error.value.field == "fetch_push_2/action"


@given(st.lists(st.integers(0, 2), min_size=1, max_size=6), st.integers(0, 2**32))
@settings(max_examples=60, deadline=None)
def test_raw_step_batch_codec_writes_the_reference_and_reads_any_order(order: list[int], seed: int) -> None:
    """Fast encode = reference bytes (deserialized); fast-or-learned decode = reference decode, every order."""
    rng = np.random.default_rng(seed)
    codec = RawStepBatchCodec([(sim, SIZES) for sim in SIMS])
    entries = [(i, record(rng, episode=int(rng.integers(0, 9)), step=int(rng.integers(0, 50)))) for i in order]
    raw = codec.encode(entries)
    reference = to_msg(batch.encode_steps([(SIMS[i], r) for i, r in entries]))
    assert deserialize_message(raw, Float64MultiArray) == reference
    for _ in range(2):  # the first read of an unknown order learns it, the second takes the fast path
        decoded = codec.records(raw)
        assert [i for i, _ in decoded] == order
        assert all(d.to_record().equals(r) for (_, d), (_, r) in zip(decoded, entries, strict=True))
    assert codec.decode(raw) is not None
    assert codec.decode(serialize_message(reference)) is not None  # the reference's bytes read fast too


def test_the_two_common_layouts_are_known_from_the_start() -> None:
    rng = np.random.default_rng(3)
    codec = RawStepBatchCodec([(sim, SIZES) for sim in SIMS])
    once = to_msg(batch.encode_steps([(sim, record(rng)) for sim in SIMS]))
    twice = to_msg(batch.encode_steps([(sim, record(rng, step=s, done=s == 50)) for sim in SIMS for s in (50, 0)]))
    assert codec.decode(serialize_message(once)) is not None
    assert codec.decode(serialize_message(twice)) is not None


def test_raw_step_batch_codec_defers_bad_values_and_raises_the_reference_error() -> None:
    rng = np.random.default_rng(4)
    codec = RawStepBatchCodec([(sim, SIZES) for sim in SIMS])
    message = to_msg(batch.encode_steps([(sim, record(rng)) for sim in SIMS]))
    values = np.asarray(message.data)
    values[-1] = 0.5  # the last record's is_success flag
    message.data = values.tolist()
    raw = serialize_message(message)
    assert codec.decode(raw) is None
    with pytest.raises(ContractError) as error:
        codec.records(raw)
    assert error.value.field == "fetch_push_2/is_success" and error.value.violation is Violation.BAD_FLAG
    with pytest.raises(ContractError, match="undecodable"):
        codec.records(b"\x00\x01\x00\x00garbage")


def test_raw_command_batch_codec_matches_the_reference() -> None:
    codec = RawCommandBatchCodec([(sim, 4) for sim in SIMS])
    entries = [(i, 10 + i, 3, np.linspace(-1, 1, 4) * (i + 1) / 3) for i in range(3)]
    raw = codec.encode(entries)
    reference = to_msg(batch.encode_commands([(SIMS[i], JointCommand(e, k, a)) for i, e, k, a in entries]))
    assert deserialize_message(raw, Float64MultiArray) == reference
    fast = codec.decode(raw)
    assert fast is not None and [(i, e, k, a.tolist()) for i, e, k, a in fast] == [
        (i, e, k, a.tolist()) for i, e, k, a in entries]  # fmt: skip
    partial = serialize_message(to_msg(batch.encode_commands([(SIMS[1], JointCommand(1, 1, np.zeros(4)))])))
    assert codec.decode(partial) is None and codec.commands(partial)[0][:3] == (1, 1, 1)
    assert codec.decode(partial) is not None  # learned
    bad = to_msg(batch.encode_commands([(SIMS[0], JointCommand(1, 1, np.zeros(4)))]))
    bad.data = [1.5, *list(bad.data)[1:]]  # a non-integer episode id
    with pytest.raises(ContractError) as error:
        codec.commands(serialize_message(bad))
    assert error.value.field == "fetch_push_0/episode" and error.value.violation is Violation.NON_INTEGER


def test_spec_batch_key_is_optional_and_validated() -> None:
    spec = EnvSpec("fetch_push_0", "FetchPush-v4", 0, 25, 3, 4, ("x", "y", "z", "g"), (-1.0,) * 4, (1.0,) * 4, 50, 0.04)
    assert "batch" not in spec.to_json()  # a sim on its own topics announces what it always did
    assert EnvSpec.from_json(spec.to_json()) == spec
    batched = EnvSpec.from_json(spec.to_json().replace('{"action_high"', '{"batch": "fetch_push_b0", "action_high"'))
    assert batched.batch == "fetch_push_b0" and EnvSpec.from_json(batched.to_json()) == batched
    with pytest.raises(ContractError, match="batch"):
        EnvSpec.from_json(spec.to_json().replace('{"action_high"', '{"batch": "Bad Id", "action_high"'))
    with pytest.raises(ContractError, match="batch"):
        EnvSpec.from_json(spec.to_json().replace('{"action_high"', '{"batch": 3, "action_high"'))
    assert step_batch_topic("fetch_push_b0") == "/pher/fetch_push_b0/step_batch"
    assert command_batch_topic("fetch_push_b0") == "/pher/fetch_push_b0/command_batch"
