"""Hypothesis strategies for every record of the contract."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from pher_msgs_py import EnvSpec, JointCommand, LearnerStats, PolicyStats, StepRecord, WeightsPayload

ids = st.integers(min_value=0, max_value=2**53)
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


def vectors(size: int | None = None) -> st.SearchStrategy[np.ndarray]:
    shape = st.just((size,)) if size is not None else st.integers(1, 70).map(lambda n: (n,))
    return shape.flatmap(lambda s: hnp.arrays(np.float64, s, elements=finite))


@st.composite
def step_records(draw: st.DrawFn) -> StepRecord:
    goal = draw(st.integers(1, 7))
    return StepRecord(
        episode=draw(ids),
        step=draw(ids),
        observation=draw(vectors()),
        achieved_goal=draw(vectors(goal)),
        desired_goal=draw(vectors(goal)),
        action=draw(vectors()),
        reward=draw(finite),
        terminated=draw(st.booleans()),
        truncated=draw(st.booleans()),
        is_success=draw(st.booleans()),
    )


joint_commands = st.builds(JointCommand, episode=ids, step=ids, action=vectors())


@st.composite
def env_specs(draw: st.DrawFn) -> EnvSpec:
    actions = draw(st.integers(1, 20))
    low = draw(st.lists(st.floats(-1e6, 1e6), min_size=actions, max_size=actions))
    width = draw(st.lists(st.floats(1e-3, 1e6), min_size=actions, max_size=actions))
    return EnvSpec(
        sim_id=draw(st.from_regex(r"[a-z][a-z0-9_]{0,20}", fullmatch=True)),
        env_id=draw(st.text(min_size=1, max_size=40)),
        seed=draw(st.integers(0, 2**31)),
        observation_size=draw(st.integers(1, 100)),
        goal_size=draw(st.integers(1, 7)),
        action_size=actions,
        action_names=tuple(draw(st.lists(st.text(max_size=10), min_size=actions, max_size=actions))),
        action_low=tuple(low),
        action_high=tuple(lo + w for lo, w in zip(low, width, strict=True)),
        max_episode_steps=draw(st.integers(1, 10_000)),
        dt=draw(st.floats(1e-6, 10.0)),
        mode=draw(st.sampled_from(["lockstep", "free_running"])),
        step_timeout_s=draw(st.floats(0, 100)),
        joint_names=tuple(draw(st.lists(st.text(max_size=12), max_size=30))),
    )


@st.composite
def weights_payloads(draw: st.DrawFn) -> WeightsPayload:
    count = draw(st.integers(0, 5))
    tensors = {}
    for i in range(count):
        dtype = draw(st.sampled_from([np.float32, np.float64]))
        shape = draw(hnp.array_shapes(min_dims=1, max_dims=3, min_side=0, max_side=6))
        elements = st.floats(allow_nan=False, allow_infinity=False, width=32 if dtype == np.float32 else 64)
        tensors[f"t{i}.{draw(st.sampled_from(['weight', 'bias', 'mean']))}"] = draw(
            hnp.arrays(dtype, shape, elements=elements)
        )
    metadata = draw(
        st.dictionaries(
            st.text(max_size=8), st.one_of(st.text(max_size=8), st.integers(-(2**40), 2**40), finite), max_size=4
        )
    )
    return WeightsPayload(version=draw(st.integers(0, 2**40)), tensors=tensors, metadata=metadata)


counters = st.integers(0, 2**53)
nan_or_finite = st.one_of(finite, st.just(float("nan")))
learner_stats = st.builds(
    LearnerStats,
    **{name: counters for name in LearnerStats.INTEGER_FIELDS},
    **{
        name: nan_or_finite
        for name in ("buffer_fill", "mean_abs_td", "mean_q", "test_success", "updates_per_s", "wall_s")
    },
)
policy_stats = st.builds(
    PolicyStats,
    **{name: counters for name in PolicyStats.INTEGER_FIELDS},
    **{name: nan_or_finite for name in ("mean_batch_size", "latency_mean_ms", "latency_p99_ms")},
)
