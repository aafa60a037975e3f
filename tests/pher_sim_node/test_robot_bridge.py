"""The robot bridge's core without DDS: ticks and records, clipping, the command timeout, the e-stop and the
statistics, with an explicit clock (``now_s``) and a point robot whose state is the sum of the applied actions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pher_msgs_py.labelled import FloatArray
from pher_sim_node.robot import Robot, RobotError, RobotSpec
from pher_sim_node.robot_bridge import BridgeConfig, BridgeCore, CommandResult, TimeoutAction

PERIOD = 0.04


class PointRobot(Robot):
    """x ∈ R², x ← x + a at each apply; the goal is (1, 1) + the episode count; success within 0.1."""

    def __init__(self, max_episode_steps: int = 5) -> None:
        self.spec = RobotSpec("Point-v0", 2, 2, ("x", "y"), (-1.0, -1.0), (1.0, 1.0), max_episode_steps)
        self.position = np.zeros(2)
        self.applied: list[FloatArray] = []
        self.resets: list[int | None] = []

    def reset(self, seed: int | None) -> None:
        self.position = np.zeros(2)
        self.resets.append(seed)

    def next_goal(self) -> FloatArray:
        return np.ones(2) * len(self.resets)

    def apply(self, action: FloatArray) -> None:
        self.applied.append(action)
        self.position = self.position + action

    def observe(self) -> FloatArray:
        return self.position.copy()

    def achieved_goal(self) -> FloatArray:
        return self.position.copy()

    def compute_reward(self, achieved_goal: FloatArray, desired_goal: FloatArray) -> float:
        return -float(np.linalg.norm(achieved_goal - desired_goal) > 0.1)

    def is_success(self, achieved_goal: FloatArray, desired_goal: FloatArray) -> bool:
        return self.compute_reward(achieved_goal, desired_goal) == 0.0


def make(timeout_s: float = 0.1, action: TimeoutAction = TimeoutAction.ZERO, **kwargs: object) -> BridgeCore:
    config = BridgeConfig("point_0", rate_hz=1 / PERIOD, command_timeout_s=timeout_s, timeout_action=action,
                          seed=7, **kwargs)  # type: ignore[arg-type]  # fmt: skip
    return BridgeCore(PointRobot(), config)


def robot_of(core: BridgeCore) -> PointRobot:
    assert isinstance(core.robot, PointRobot)
    return core.robot


def test_the_spec_announces_the_robot_as_a_free_running_sim() -> None:
    core = make()
    assert core.spec.env_id == "Point-v0" and core.spec.mode == "free_running"
    assert core.spec.dt == pytest.approx(PERIOD) and core.spec.step_timeout_s == 0.1
    assert core.spec.action_names == ("x", "y") and core.spec.max_episode_steps == 5


def test_an_episode_applies_each_held_command_and_closes_at_the_time_limit() -> None:
    core = make(timeout_s=0)
    (start,) = core.tick(0.0)
    assert (start.episode, start.step) == (0, 0) and robot_of(core).resets == [7]
    assert core.on_command(0, 0, np.array([0.25, 0.5]), 0.01) is CommandResult.HELD
    records = []
    for k in range(1, 6):
        (record,) = core.tick(k * PERIOD)
        records.append(record)
        assert core.on_command(0, k, np.array([0.25, 0.5]), k * PERIOD + 0.01) is CommandResult.HELD
    assert [r.step for r in records] == [1, 2, 3, 4, 5]
    np.testing.assert_array_equal(records[-1].observation, [1.25, 2.5])
    np.testing.assert_array_equal(records[0].action, [0.25, 0.5])
    assert [r.truncated for r in records] == [False] * 4 + [True]
    assert records[-1].reward == -1.0 and not records[-1].is_success
    (next_start,) = core.tick(6 * PERIOD)
    assert (next_start.episode, next_start.step) == (1, 0) and robot_of(core).resets == [7, None]
    np.testing.assert_array_equal(next_start.desired_goal, [2.0, 2.0])


def test_reward_and_success_are_the_robots_on_the_record() -> None:
    core = make(timeout_s=0)
    core.tick(0.0)
    core.on_command(0, 0, np.array([1.0, 1.0]), 0.0)
    (record,) = core.tick(PERIOD)
    assert record.reward == 0.0 and record.is_success


def test_no_command_yet_means_nothing_is_applied() -> None:
    core = make(timeout_s=0)
    core.tick(0.0)
    (record,) = core.tick(PERIOD)
    assert robot_of(core).applied == [] and not record.action.any()


def test_out_of_range_commands_are_clipped_to_the_bounds_and_counted() -> None:
    core = make(timeout_s=0)
    core.tick(0.0)
    assert core.on_command(0, 0, np.array([3.0, -0.5]), 0.0) is CommandResult.CLIPPED
    (record,) = core.tick(PERIOD)
    np.testing.assert_array_equal(robot_of(core).applied[-1], [1.0, -0.5])
    np.testing.assert_array_equal(record.action, [1.0, -0.5])
    assert core.statistics.commands[CommandResult.CLIPPED] == 1


@pytest.mark.parametrize(
    ("action", "result"),
    [(np.array([np.nan, 0.0]), CommandResult.NON_FINITE), (np.array([0.0, np.inf]), CommandResult.NON_FINITE),
     (np.zeros(3), CommandResult.WRONG_SIZE)],
)  # fmt: skip
def test_bad_commands_are_never_held(action: FloatArray, result: CommandResult) -> None:
    core = make(timeout_s=0)
    core.tick(0.0)
    assert core.on_command(0, 0, action, 0.0) is result
    core.tick(PERIOD)
    assert robot_of(core).applied == [] and core.statistics.commands[result] == 1


def test_commands_are_addressed_like_the_free_running_sims() -> None:
    core = make(timeout_s=0)
    core.tick(0.0)
    core.tick(PERIOD)
    core.tick(2 * PERIOD)  # now at (0, 2)
    assert core.on_command(0, 3, np.zeros(2), 0.1) is CommandResult.EARLY
    assert core.on_command(1, 0, np.zeros(2), 0.1) is CommandResult.EARLY
    assert core.on_command(0, 1, np.zeros(2), 0.1) is CommandResult.HELD
    assert core.on_command(0, 1, np.zeros(2), 0.1) is CommandResult.DUPLICATE
    assert core.on_command(0, 0, np.zeros(2), 0.1) is CommandResult.STALE
    assert core.on_command(0, 2, np.ones(2), 0.1) is CommandResult.HELD


@pytest.mark.parametrize("action", list(TimeoutAction))
def test_a_stale_command_is_held_or_zeroed_after_the_timeout(action: TimeoutAction) -> None:
    core = make(timeout_s=0.1, action=action)
    core.tick(0.0)
    core.on_command(0, 0, np.array([0.5, 0.5]), 0.0)
    core.tick(0.05)
    core.tick(0.10)  # 0.10 s old: still fresh
    assert core.statistics.timeouts == 0 and not core.timed_out
    (stale,) = core.tick(0.15)
    core.tick(0.20)
    expected = [0.5, 0.5] if action is TimeoutAction.HOLD else [0.0, 0.0]
    np.testing.assert_array_equal(stale.action, expected)
    np.testing.assert_array_equal(robot_of(core).applied[-1], expected)
    assert core.statistics.timeouts == 1 and core.statistics.timeout_ticks == 2 and core.timed_out
    assert core.on_command(0, 4, np.array([-0.5, 0.0]), 0.21) is CommandResult.HELD
    (fresh,) = core.tick(0.25)
    np.testing.assert_array_equal(fresh.action, [-0.5, 0.0])
    assert not core.timed_out and core.statistics.timeouts == 1


def test_the_estop_stops_every_apply_and_clearing_waits_for_a_fresh_command() -> None:
    core = make(timeout_s=0)
    core.tick(0.0)
    core.on_command(0, 0, np.array([0.1, 0.1]), 0.0)
    core.tick(PERIOD)
    assert core.set_estop(True, 0.05) and not core.set_estop(True, 0.05)
    applied = len(robot_of(core).applied)
    (stopped,) = core.tick(2 * PERIOD)
    assert core.on_command(0, 2, np.array([0.5, 0.5]), 0.09) is CommandResult.ESTOPPED
    core.tick(3 * PERIOD)
    assert len(robot_of(core).applied) == applied and not stopped.action.any()
    assert core.statistics.estopped_ticks == 2 and core.statistics.estop_engagements == 1
    assert core.set_estop(False, 0.13)
    (cleared,) = core.tick(4 * PERIOD)  # the command before the stop is not resumed
    assert len(robot_of(core).applied) == applied and not cleared.action.any()
    assert core.on_command(0, 4, np.array([0.2, 0.0]), 0.17) is CommandResult.HELD
    core.tick(5 * PERIOD)
    np.testing.assert_array_equal(robot_of(core).applied[-1], [0.2, 0.0])


def test_no_reset_moves_the_robot_while_the_estop_is_engaged() -> None:
    core = make(timeout_s=0, start_estopped=True)
    assert core.tick(0.0) == () and robot_of(core).resets == []
    core.set_estop(False, 0.01)
    core.tick(PERIOD)
    for k in range(2, 7):
        core.tick(k * PERIOD)
    assert core.current is not None and core.current.truncated
    core.set_estop(True, 0.3)
    assert core.tick(0.32) == () and core.tick(0.36) == () and robot_of(core).resets == [7]
    core.set_estop(False, 0.4)
    (start,) = core.tick(0.44)
    assert (start.episode, start.step) == (1, 0) and robot_of(core).resets == [7, None]


def test_a_reset_request_starts_a_new_episode_at_the_next_tick() -> None:
    core = make(timeout_s=0)
    core.tick(0.0)
    core.tick(PERIOD)
    core.request_reset()
    (start,) = core.tick(2 * PERIOD)
    assert (start.episode, start.step) == (1, 0)


def test_statistics_measure_the_tick_interval_overruns_and_the_command_latency() -> None:
    core = make(timeout_s=0)
    core.tick(0.0)
    core.on_command(0, 0, np.zeros(2), 0.003)
    core.tick(0.04)
    core.on_command(0, 1, np.zeros(2), 0.045)
    core.tick(0.08)
    core.tick(0.2)  # 0.12 s: an overrun (> 1.5 periods)
    values = core.statistics.values()
    assert values["tick_interval_s_min"] == pytest.approx(0.04) and values["tick_interval_s_max"] == pytest.approx(0.12)
    assert values["tick_interval_s_mean"] == pytest.approx(0.2 / 3) and values["overruns"] == 1
    assert values["command_latency_s_mean"] == pytest.approx(0.004) and values[
        "command_latency_s_max"
    ] == pytest.approx(0.005)
    assert values["commands_held"] == 2 and values["ticks"] == 4 and values["actions_applied"] == 3
    core.statistics.clear_window()
    assert math.isnan(core.statistics.values()["tick_interval_s_mean"])
    assert core.statistics.values()["ticks"] == 4  # counters are not windowed


def test_a_robot_that_returns_a_bad_observation_is_refused() -> None:
    core = make(timeout_s=0)
    core.tick(0.0)
    robot_of(core).position = np.array([np.nan, 0.0])
    with pytest.raises(RobotError, match=r"robot.observe\(\) contains NaN"):
        core.tick(PERIOD)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"rate_hz": 0.0}, "rate_hz"), ({"command_timeout_s": -1.0}, "command_timeout_s"), ({"seed": -1}, "seed"),
     ({"sim_id": "Bad Id"}, "sim_id")],
)  # fmt: skip
def test_bad_config_values_are_refused(kwargs: dict[str, object], message: str) -> None:
    values: dict[str, object] = {"sim_id": "point_0", **kwargs}
    with pytest.raises(ValueError, match=message):
        BridgeConfig(**values)  # type: ignore[arg-type]


def test_the_simulated_fetch_reach_hardware_gives_the_envs_own_records() -> None:
    """Behind the core, the example hardware's records are those of gymnasium's FetchReach-v4 stepped with the
    same actions (the bridge adds nothing to the physics)."""
    import gymnasium as gym

    from examples.simulated_fetch_reach import SimulatedFetchReach

    core = BridgeCore(SimulatedFetchReach(), BridgeConfig("reach_robot", command_timeout_s=0, seed=3))
    env = gym.make("FetchReach-v4")
    observation, _ = env.reset(seed=3)
    (start,) = core.tick(0.0)
    np.testing.assert_array_equal(start.observation, observation["observation"])
    rng = np.random.default_rng(0)
    for k in range(5):
        action = rng.uniform(-1, 1, size=4)
        core.on_command(0, k, action, k * 0.04)
        (record,) = core.tick((k + 1) * 0.04)
        observation, reward, _, _, info = env.step(action)
        np.testing.assert_array_equal(record.observation, observation["observation"])
        np.testing.assert_array_equal(record.desired_goal, observation["desired_goal"])
        assert record.reward == reward and record.is_success == bool(info["is_success"])
