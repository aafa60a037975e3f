"""Step batches for the recorder's and ``pher-bag info``'s tests: lockstep rounds of three sims in one batch.

Round by round (``a1/2T`` is sim_a's episode 1 step 2, closing it; every other record is open)::

    0  a0/0  b0/0  c0/0
    1  a0/1  b0/1  c0/1
    2  a0/2T a1/0  b0/2T b1/0  c0/2T c1/0     every sim closes an episode and begins the next
    3  a1/1  b1/1  c1/1
    4  a1/1  b1/1  c1/1                       the whole round republished (the process timed out)
    5  a1/2T a2/0  b1/2  c1/2                 sim_a alone (terminated, not truncated)
    6  a2/1  b1/3T b2/0  c1/3T c2/0           sim_b and sim_c
    7  b2/1                                   sim_b alone republished
    8  a2/2T a3/0  b2/2T b3/0  c2/1           sim_a and sim_b (sim_b: terminated and truncated, one episode)
    9  a3/1  b3/1  c2/2

Closed: sim_a 3 (rounds 2, 5, 8), sim_b 3 (2, 6, 8), sim_c 2 (2, 6); 6 distinct layouts (sim sequences).
"""

from __future__ import annotations

import dataclasses

from rclpy.serialization import serialize_message

from pher_msgs_py import SegmentSizes, StepRecord, batch
from pher_msgs_py.bag import BagRecorderCore
from pher_msgs_py.bag.recorder import STEP_TYPE
from pher_msgs_py.batch_codec import RawStepBatchCodec
from pher_msgs_py.ros_messages import to_msg
from pher_msgs_py.topics import step_batch_topic, step_topic
from tests.pher_msgs_py.bag.messages import step_record

BATCH = "fetch_push_b0"
SIMS = ("sim_a", "sim_b", "sim_c")
SIZES = SegmentSizes(observation=10, goal=3, action=4)  # those of messages.step_record()
EPISODES = {"sim_a": 3, "sim_b": 3, "sim_c": 2}
"""The episodes the rounds close, per sim."""
CLOSED_PER_ROUND = [0, 0, 3, 0, 0, 1, 2, 0, 2, 0]
DISTINCT_LAYOUTS = 6

Round = list[tuple[str, StepRecord]]

_ROUNDS = """
a0/0 b0/0 c0/0
a0/1 b0/1 c0/1
a0/2T a1/0 b0/2T b1/0 c0/2T c1/0
a1/1 b1/1 c1/1
a1/1 b1/1 c1/1
a1/2E a2/0 b1/2 c1/2
a2/1 b1/3T b2/0 c1/3T c2/0
b2/1
a2/2T a3/0 b2/2B b3/0 c2/1
a3/1 b3/1 c2/2
"""


def _record(token: str) -> tuple[str, StepRecord]:
    """``a1/2T``: sim_a, episode 1, step 2, truncated (``E``: terminated only, ``B``: both, none: open)."""
    sim = f"sim_{token[0]}"
    episode, _, rest = token[1:].partition("/")
    flag = rest[-1] if rest[-1].isalpha() else ""
    step = int(rest.rstrip("TEB"))
    record = step_record(int(episode), step, flag in ("T", "B"), seed=SIMS.index(sim))
    return sim, dataclasses.replace(record, terminated=flag in ("E", "B"))


def rounds() -> list[Round]:
    return [[_record(token) for token in line.split()] for line in _ROUNDS.strip().splitlines()]


def batch_messages(rounds_: list[Round]) -> list[bytes]:
    """One serialized batch per round, alternately from rclpy (the reference codec) and the fast codec, whose
    alignment padding differs (rclpy's is not even the same from one call to the next)."""
    codec = RawStepBatchCodec([(sim, SIZES) for sim in SIMS])
    out = []
    for i, entries in enumerate(rounds_):
        if i % 2:
            out.append(codec.encode([(SIMS.index(sim), record) for sim, record in entries]))
        else:
            out.append(bytes(serialize_message(to_msg(batch.encode_steps(entries)))))
    return out


def write_batches(core: BagRecorderCore, rounds_: list[Round], t0: int = 1_000_000_000) -> list[bytes]:
    """The rounds on ``/pher/<BATCH>/step_batch``, 0.25 s apart from ``t0``; returns the bytes written."""
    messages = batch_messages(rounds_)
    for i, data in enumerate(messages):
        core.write(step_batch_topic(BATCH), STEP_TYPE, data, t0 + i * 250_000_000)
    return messages


def write_per_sim(core: BagRecorderCore, rounds_: list[Round]) -> None:
    """The same records, each on its sim's own ``/pher/<sim>/step``, in the rounds' order."""
    t = 1_000
    for entries in rounds_:
        for sim, record in entries:
            core.write(step_topic(sim), STEP_TYPE, serialize_message(to_msg(record)), t := t + 1)
