"""DDS-free tests of SimCore's lockstep state machine: every command kind in every state, timeouts, seeding."""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np
import pytest
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from pher_msgs_py import JointCommand, StepRecord
from pher_sim_node.config import Mode, SimConfig, TimeoutPolicy
from pher_sim_node.core import SimCore
from pher_sim_node.outcomes import OutcomeKind, Reject

ENV_ID = "FetchReach-v4"
EPISODE_STEPS = 4
SEED = 11


def make_core(**overrides: object) -> SimCore:
    settings: dict[str, object] = {"env_id": ENV_ID, "seed": SEED, "max_episode_steps": EPISODE_STEPS}
    settings.update(overrides)
    return SimCore(SimConfig(**settings))  # type: ignore[arg-type]


def valid_action(core: SimCore, value: float = 0.3) -> np.ndarray:
    return np.full(core.spec.action_size, value)


def answer(core: SimCore, times: int = 1) -> None:
    for _ in range(times):
        outcome = core.handle_command(JointCommand(core.current.episode, core.current.step, valid_action(core)))
        assert outcome.kind is OutcomeKind.APPLIED


def answer_then_reset(core: SimCore) -> None:
    answer(core, 2)
    core.reset()


# ---- states: a name and how to reach it from a fresh core -------------------------------------------------
STATES: dict[str, Callable[[SimCore], None]] = {
    "fresh": lambda core: None,
    "mid_episode": lambda core: answer(core, 2),
    "last_step": lambda core: answer(core, EPISODE_STEPS - 1),
    "next_episode": lambda core: answer(core, EPISODE_STEPS),
    "after_reset_service": lambda core: answer_then_reset(core),
}


def raw_command(
    episode: float,
    step: float,
    action: list[float],
    labels: tuple[str, ...] = ("episode", "step", "action"),
    strides: tuple[int, ...] | None = None,
) -> Float64MultiArray:
    message = Float64MultiArray()
    sizes = (1, 1, len(action))[: len(labels)] if len(labels) <= 3 else (1, 1, len(action), 1)
    offsets = strides if strides is not None else tuple(int(sum(sizes[:i])) for i in range(len(sizes)))
    message.layout.dim = [
        MultiArrayDimension(label=label, size=size, stride=offset)
        for label, size, offset in zip(labels, sizes, offsets, strict=True)
    ]
    data = [float(episode), float(step), *action]
    if len(labels) == 4:
        data.append(0.0)
    message.data = data[: sum(sizes)]
    return message


# Each bad kind: (name, expected reject, builder(core) -> command). Builders address the *current* step,
# so only the defect under test can cause the rejection.
def _current(core: SimCore) -> tuple[int, int]:
    return core.current.episode, core.current.step


BAD_COMMANDS: list[tuple[str, Reject, Callable[[SimCore], object]]] = [
    ("too_long", Reject.WRONG_SIZE, lambda c: raw_command(*_current(c), [0.1] * (c.spec.action_size + 1))),
    ("too_short", Reject.WRONG_SIZE, lambda c: raw_command(*_current(c), [0.1] * (c.spec.action_size - 1))),
    ("object_wrong_size", Reject.WRONG_SIZE, lambda c: JointCommand(*_current(c), np.zeros(c.spec.action_size + 2))),
    ("nan", Reject.NON_FINITE, lambda c: raw_command(*_current(c), [float("nan")] + [0.0] * (c.spec.action_size - 1))),
    ("inf", Reject.NON_FINITE, lambda c: raw_command(*_current(c), [0.0] * (c.spec.action_size - 1) + [float("inf")])),
    ("minus_inf", Reject.NON_FINITE, lambda c: raw_command(*_current(c), [float("-inf")] * c.spec.action_size)),
    ("nan_step", Reject.NON_FINITE, lambda c: raw_command(c.current.episode, float("nan"), [0.0] * c.spec.action_size)),
    (
        "above_high",
        Reject.OUT_OF_RANGE,
        lambda c: raw_command(*_current(c), [1.0000001] + [0.0] * (c.spec.action_size - 1)),
    ),
    ("below_low", Reject.OUT_OF_RANGE, lambda c: raw_command(*_current(c), [0.0] * (c.spec.action_size - 1) + [-2.0])),
    ("missing_label", Reject.MALFORMED, lambda c: raw_command(*_current(c), [0.0], labels=("episode", "step"))),
    (
        "extra_label",
        Reject.MALFORMED,
        lambda c: raw_command(*_current(c), [0.0] * c.spec.action_size, labels=("episode", "step", "action", "bonus")),
    ),
    (
        "renamed_label",
        Reject.MALFORMED,
        lambda c: raw_command(*_current(c), [0.0] * c.spec.action_size, labels=("episode", "step", "actions")),
    ),
    (
        "bad_stride",
        Reject.MALFORMED,
        lambda c: raw_command(*_current(c), [0.0] * c.spec.action_size, strides=(0, 1, 3)),
    ),
    ("fractional_step", Reject.MALFORMED, lambda c: raw_command(c.current.episode, c.current.step + 0.5, [0.0] * 4)),
    ("negative_episode", Reject.MALFORMED, lambda c: raw_command(-1, c.current.step, [0.0] * 4)),
    ("empty", Reject.MALFORMED, lambda c: Float64MultiArray()),
    ("early_step", Reject.EARLY, lambda c: JointCommand(c.current.episode, c.current.step + 1, valid_action(c))),
    ("early_episode", Reject.EARLY, lambda c: JointCommand(c.current.episode + 1, 0, valid_action(c))),
    ("far_future", Reject.EARLY, lambda c: JointCommand(c.current.episode, 2**53, valid_action(c))),
]


def _snapshot(core: SimCore) -> tuple[StepRecord, bytes, dict[str, int], float]:
    _names, position, velocity, _effort = core.joint_state()
    return core.current, position.tobytes() + velocity.tobytes(), core.counters.as_dict(), core.sim_time_s


def _assert_not_applied(core: SimCore, before: tuple[StepRecord, bytes, dict[str, int], float], reject: Reject) -> None:
    record, state, counters, sim_time = before
    assert core.current is record, "a rejected command must not advance the record"
    assert _snapshot(core)[1] == state, "a rejected command must not move the robot"
    assert core.sim_time_s == sim_time
    after = core.counters.as_dict()
    expected = dict(counters)
    expected[f"rejected_{reject.value}"] += 1
    expected["rejected_total"] += 1
    assert after == expected, "exactly the counter of this kind must increase"


@pytest.mark.parametrize("state", sorted(STATES))
@pytest.mark.parametrize(("kind", "reject", "build"), BAD_COMMANDS, ids=[name for name, _, _ in BAD_COMMANDS])
def test_bad_command_is_never_applied_and_counted(
    state: str, kind: str, reject: Reject, build: Callable[[SimCore], object]
) -> None:
    core = make_core()
    STATES[state](core)
    before = _snapshot(core)
    outcome = core.handle_command(build(core))  # type: ignore[arg-type]
    assert outcome.kind is OutcomeKind.REJECTED, outcome
    assert outcome.reject is reject, (kind, outcome.detail)
    assert outcome.records == ()
    _assert_not_applied(core, before, reject)


@pytest.mark.parametrize("state", ["mid_episode", "last_step", "next_episode", "after_reset_service"])
def test_duplicate_of_last_applied_and_stale_commands(state: str) -> None:
    core = make_core()
    STATES[state](core)
    last = core._last_applied  # the duplicate must address exactly the last applied step
    assert last is not None
    before = _snapshot(core)
    outcome = core.handle_command(JointCommand(last[0], last[1], valid_action(core)))
    assert outcome.reject is Reject.DUPLICATE
    _assert_not_applied(core, before, Reject.DUPLICATE)
    if last != (0, 0):
        before = _snapshot(core)
        outcome = core.handle_command(JointCommand(0, 0, valid_action(core)))
        assert outcome.reject is Reject.STALE, outcome.detail
        _assert_not_applied(core, before, Reject.STALE)


@pytest.mark.parametrize("value", [float("nan"), float("inf"), -float("inf")])
def test_handle_decoded_rejects_non_finite_actions(value: float) -> None:
    """handle_decoded checks finiteness itself: NaN compares false with both bounds, so a bounds check alone
    would let a NaN action through the pre-decoded path."""
    core = make_core()
    before = _snapshot(core)
    outcome = core.handle_decoded(0, 0, np.array([0.0, value, 0.0, 0.0]))
    assert outcome.reject is Reject.NON_FINITE
    _assert_not_applied(core, before, Reject.NON_FINITE)


def test_fresh_core_has_nothing_stale_or_duplicate() -> None:
    """At (0, 0) nothing precedes the current step, so every other address is early."""
    core = make_core()
    assert core.handle_command(JointCommand(0, 1, valid_action(core))).reject is Reject.EARLY
    assert core.counters.rejected[Reject.DUPLICATE] == core.counters.rejected[Reject.STALE] == 0


@pytest.mark.parametrize("state", sorted(STATES))
def test_valid_command_applies_once_and_records_the_applied_action(state: str) -> None:
    core = make_core()
    STATES[state](core)
    episode, step = core.current.episode, core.current.step
    action = np.array([0.5, -0.25, 1.0, -1.0])  # the bounds themselves are in range
    outcome = core.handle_command(JointCommand(episode, step, action))
    assert outcome.kind is OutcomeKind.APPLIED
    record = outcome.records[0]
    assert (record.episode, record.step) == (episode, step + 1)
    assert record.action.tobytes() == action.tobytes()
    assert core.counters.applied == (step + 1) + (EPISODE_STEPS if state == "next_episode" else 0) + (
        2 if state == "after_reset_service" else 0
    )
    if step + 1 == EPISODE_STEPS:
        assert record.truncated and not record.terminated
        assert len(outcome.records) == 2
        assert (outcome.records[1].episode, outcome.records[1].step) == (episode + 1, 0)
        assert core.current is outcome.records[1]
    else:
        assert len(outcome.records) == 1 and not record.done
        assert core.current is record


def test_step_zero_record() -> None:
    core = make_core()
    first = core.current
    assert (first.episode, first.step, first.reward) == (0, 0, 0.0)
    assert first.action.tobytes() == np.zeros(4).tobytes()
    assert not (first.terminated or first.truncated or first.is_success)


def _replay(env_id: str, seed: int, records: list[StepRecord], resets_between: set[int] = frozenset()) -> None:
    """Replay the stream in a local gymnasium env: each episode id is one env.reset(), the first one seeded."""
    env = gym.make(env_id, max_episode_steps=EPISODE_STEPS)
    observation = None
    for record in records:
        if record.step == 0:
            observation, info = env.reset(seed=seed if record.episode == 0 else None)
            reward, terminated, truncated, success = 0.0, False, False, False
        else:
            observation, reward, terminated, truncated, info = env.step(record.action)
            success = bool(info["is_success"])
        for key in ("observation", "achieved_goal", "desired_goal"):
            assert observation[key].tobytes() == getattr(record, key).tobytes(), (record.episode, record.step, key)
        assert (float(reward), terminated, truncated, success) == (
            record.reward,
            record.terminated,
            record.truncated,
            record.is_success,
        )


@pytest.mark.parametrize("env_id", ["FetchPush-v4", "HandManipulateBlock-v1"])
def test_stream_replays_bit_for_bit_with_abandoned_episode(env_id: str) -> None:
    core = SimCore(SimConfig(env_id, seed=SEED, max_episode_steps=EPISODE_STEPS))
    rng = np.random.default_rng(0)
    records = [core.current]
    while core.current.episode < 3:
        if core.current.episode == 1 and core.current.step == 2:
            records.append(core.reset())  # abandoned episode: still one env.reset() per episode id
            continue
        action = rng.uniform(-1, 1, core.spec.action_size)
        records.extend(core.handle_command(JointCommand(core.current.episode, core.current.step, action)).records)
    _replay(env_id, SEED, records)


def test_first_episode_offsets_the_episode_ids() -> None:
    core = make_core(first_episode=2_000_000)
    assert (core.current.episode, core.current.step) == (2_000_000, 0)
    answer(core, EPISODE_STEPS)
    assert core.current.episode == 2_000_001
    assert core.handle_command(JointCommand(0, 0, valid_action(core))).reject is Reject.STALE


def test_set_seed_applies_to_the_next_reset_only() -> None:
    core = make_core()
    core.set_seed(123)
    first = core.reset()
    second = core.reset()
    env = gym.make(ENV_ID)
    expected_first, _ = env.reset(seed=123)
    expected_second, _ = env.reset()
    assert first.observation.tobytes() == expected_first["observation"].tobytes()
    assert second.desired_goal.tobytes() == expected_second["desired_goal"].tobytes()
    assert core.spec.seed == 123
    with pytest.raises(ValueError, match="seed"):
        core.set_seed(-1)


def test_republish_policy_resends_the_same_record_forever() -> None:
    core = make_core(timeout_policy=TimeoutPolicy.REPUBLISH, max_timeout_republish=1)
    answer(core)
    current = core.current
    for _ in range(5):
        outcome = core.on_timeout()
        assert outcome.kind is OutcomeKind.REPUBLISHED and outcome.records == (current,)
    assert core.current is current
    assert core.counters.timeouts == core.counters.republished == 5
    assert core.counters.timeout_truncations == 0


def test_truncate_policy_closes_the_episode_with_a_timeout_record() -> None:
    core = make_core(timeout_policy=TimeoutPolicy.TRUNCATE, max_timeout_republish=2)
    answer(core)
    waiting = core.current
    assert [core.on_timeout().kind for _ in range(2)] == [OutcomeKind.REPUBLISHED] * 2
    outcome = core.on_timeout()
    closing, next_start = outcome.records
    assert (closing.episode, closing.step) == (0, 2)
    assert closing.truncated and not closing.terminated and not closing.is_success
    assert closing.action.tobytes() == np.zeros(4).tobytes()
    for key in ("observation", "achieved_goal", "desired_goal"):
        assert getattr(closing, key).tobytes() == getattr(waiting, key).tobytes()
    expected_reward = core.env.unwrapped.compute_reward(waiting.achieved_goal, waiting.desired_goal, {})
    assert closing.reward == float(expected_reward)
    assert (next_start.episode, next_start.step) == (1, 0)
    assert core.counters.timeout_truncations == 1
    # the truncated step's command arrives late: stale, not applied
    late = core.handle_command(JointCommand(0, 1, valid_action(core)))
    assert late.reject is Reject.STALE


def test_valid_command_resets_the_timeout_count() -> None:
    core = make_core(timeout_policy=TimeoutPolicy.TRUNCATE, max_timeout_republish=1)
    core.on_timeout()
    answer(core)
    assert core.on_timeout().kind is OutcomeKind.REPUBLISHED


def test_free_running_holds_the_last_accepted_action() -> None:
    core = make_core(mode=Mode.FREE_RUNNING)
    zero = core.tick().records[0]
    assert zero.action.tobytes() == np.zeros(4).tobytes()
    action = valid_action(core, 0.7)
    assert core.handle_command(JointCommand(0, 1, action)).kind is OutcomeKind.ACCEPTED
    assert core.handle_command(JointCommand(0, 1, action)).reject is Reject.DUPLICATE
    assert core.handle_command(JointCommand(0, 0, action)).reject is Reject.STALE
    assert core.handle_command(JointCommand(0, 2, action)).reject is Reject.EARLY
    first, second = core.tick().records[0], core.tick().records[0]
    assert first.action.tobytes() == second.action.tobytes() == action.tobytes()
    assert core.counters.accepted == 1


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"env_id": "CartPole-v1"}, "'CartPole-v1' is not a goal environment: observation space is Box"),
        ({"env_id": "FetchPush-v1"}, "gym.make failed"),
        ({"env_id": "Nope-v0"}, "HandManipulateBlockRotateXYZ-v1"),
        ({"sim_id": "Bad Name"}, "sim_id"),
        ({"seed": -3}, "seed"),
        ({"step_timeout_s": -1.0}, "step_timeout_s"),
        ({"max_episode_steps": -1}, "max_episode_steps"),
        ({"max_timeout_republish": -1}, "max_timeout_republish"),
        ({"rate_hz": 0.0}, "rate_hz"),
        ({"first_episode": -1}, "first_episode"),
    ],
)
def test_config_validation(overrides: dict[str, object], match: str) -> None:
    settings: dict[str, object] = {"env_id": ENV_ID}
    settings.update(overrides)
    with pytest.raises(ValueError, match=match):
        SimConfig(**settings)  # type: ignore[arg-type]


def test_the_start_up_log_says_when_timeouts_are_off() -> None:
    """``step_timeout_s:=0.0`` (no timeouts) is logged as "no step timeout", not "timeout 0.0s republish"."""
    assert SimConfig(env_id=ENV_ID).timeout_summary == "timeout 1.0s republish"
    truncating = SimConfig(env_id=ENV_ID, step_timeout_s=0.5, timeout_policy=TimeoutPolicy.TRUNCATE)
    assert truncating.timeout_summary == "timeout 0.5s truncate"
    assert SimConfig(env_id=ENV_ID, step_timeout_s=0.0).timeout_summary == "no step timeout"


def test_physics_cpu_counts_env_steps_and_resets_only() -> None:
    """``physics_cpu_s`` (benchmarks subtract it from the sim process's CPU) grows with every applied
    command and reset, and not with a rejected command or a timeout republish."""
    core = make_core(timeout_policy=TimeoutPolicy.REPUBLISH)
    after_first_reset = core.counters.physics_cpu_s
    assert after_first_reset > 0.0
    answer(core, EPISODE_STEPS)  # the last one closes the episode and resets
    after_episode = core.counters.physics_cpu_s
    assert after_episode > after_first_reset
    assert core.handle_command(JointCommand(core.current.episode, 7, valid_action(core))).reject is Reject.EARLY
    core.on_timeout()
    assert core.counters.physics_cpu_s == after_episode
    assert "physics_cpu_s" not in core.counters.as_dict(), "as_dict holds counts, compared across runs"


def test_physics_cpu_is_the_env_calls_alone(monkeypatch: pytest.MonkeyPatch) -> None:
    """physics_cpu_s times ``env.step`` and ``env.reset`` alone, not the building and checking of the step
    record (~15 µs per step for FetchPush), which belongs to bench_ros_overhead's "sim beyond the physics".
    A fake thread clock that only the env calls (1 s each) and the record (100 s) advance
    shows what is counted."""
    from pher_sim_node import core as core_module

    core = make_core(timeout_policy=TimeoutPolicy.REPUBLISH)
    clock = [0.0]
    monkeypatch.setattr(core_module.time, "thread_time", lambda: clock[0])
    env_step, env_reset, record = core.env.step, core.env.reset, core._record

    def advancing(function: Callable[..., object], seconds: float) -> Callable[..., object]:
        def call(*args: object, **kwargs: object) -> object:
            clock[0] += seconds
            return function(*args, **kwargs)

        return call

    monkeypatch.setattr(core.env, "step", advancing(env_step, 1.0))
    monkeypatch.setattr(core.env, "reset", advancing(env_reset, 1.0))
    monkeypatch.setattr(core, "_record", advancing(record, 100.0))
    before = core.counters.physics_cpu_s
    answer(core, EPISODE_STEPS)  # EPISODE_STEPS steps, the last one closing the episode, then one reset
    assert core.counters.physics_cpu_s - before == EPISODE_STEPS + 1.0
