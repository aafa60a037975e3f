"""DDS-free tests of what SimCore does when its env fails (real MuJoCo, a fault injected by tests/…/faults.py).

What these pin: an exception from ``env.step``, or a non-finite observation or reward (which no record may
carry), is handled inside ``SimCore``. Escaping it, the failure would be taken by the single sim node for a
"rejected command" without advancing the record (the next command would step the env again, and the stream
would not match the env's transitions), and would kill the batch node's lockstep thread with every open episode.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from pher_msgs_py import JointCommand
from pher_sim_node.config import Mode, SimConfig, TimeoutPolicy
from pher_sim_node.core import SimCore
from pher_sim_node.outcomes import PROGRESS, EnvResetError, OutcomeKind, Reject
from tests.pher_sim_node.faults import Fault, FaultyEnv

ENV_ID = "FetchReach-v4"
SEED = 7


def faulty_core(fail_at: int, fault: Fault, resets_fail: bool = False, **overrides: object) -> SimCore:
    settings: dict[str, object] = {"env_id": ENV_ID, "seed": SEED}
    settings.update(overrides)
    core = SimCore(SimConfig(**settings))  # type: ignore[arg-type]
    core.env = FaultyEnv(core.env, fail_at, fault, resets_fail)
    return core


def command(core: SimCore, value: float = 0.2) -> JointCommand:
    return JointCommand(core.current.episode, core.current.step, np.full(core.spec.action_size, value))


@pytest.mark.parametrize("fault", list(Fault))
def test_a_failed_step_abandons_the_episode_and_the_next_one_starts_in_step(fault: Fault) -> None:
    """See the module docstring: the failed step yields no record of the old episode, only ``(e+1, 0)``;
    it is counted and named; the next episode is exactly the env's next ``reset()``, and the sim goes on."""
    core = faulty_core(3, fault)
    local = gym.make(ENV_ID)
    local.reset(seed=SEED)
    for _ in range(2):
        outcome = core.handle_command(command(core))
        assert outcome.kind is OutcomeKind.APPLIED
        local.step(np.full(4, 0.2))
    episode, step, sim_time = core.current.episode, core.current.step, core.sim_time_s
    failed = command(core)
    outcome = core.handle_command(failed)
    assert outcome.kind is OutcomeKind.ABANDONED and outcome.kind in PROGRESS
    assert [(r.episode, r.step) for r in outcome.records] == [(episode + 1, 0)]
    assert f"episode {episode} abandoned" in outcome.detail and f"({episode}, {step})" in outcome.detail
    assert core.counters.env_failures == 1 and core.counters.as_dict()["env_failures"] == 1
    assert core.counters.applied == 2, "a failed step is not an applied command"
    assert core.sim_time_s == sim_time, "simulated time counts applied steps only"
    cause = "InjectedFaultError: injected" if fault in (Fault.RAISE_BEFORE, Fault.RAISE_AFTER) else "ContractError"
    assert core.last_failure.startswith(f"({episode}, {step}): {cause}"), core.last_failure
    # Every episode id is one env.reset() call: the new episode is the local env's next reset.
    expected, _ = local.reset()
    assert outcome.records[0].desired_goal.tobytes() == expected["desired_goal"].tobytes()
    assert outcome.records[0].observation.tobytes() == expected["observation"].tobytes()
    # The failed command is now stale; the new episode steps normally.
    assert core.handle_command(failed).reject is Reject.STALE
    assert core.handle_command(command(core)).kind is OutcomeKind.APPLIED
    assert (core.current.episode, core.current.step) == (episode + 1, 1)
    assert core.counters.env_failures == 1


def test_a_failed_free_running_tick_starts_the_next_episode_with_the_action_released() -> None:
    core = faulty_core(2, Fault.RAISE_BEFORE, mode=Mode.FREE_RUNNING)
    assert core.handle_command(command(core, 0.5)).kind is OutcomeKind.ACCEPTED
    assert core.tick().kind is OutcomeKind.APPLIED
    outcome = core.tick()
    assert outcome.kind is OutcomeKind.ABANDONED and [(r.episode, r.step) for r in outcome.records] == [(1, 0)]
    assert core.tick().records[0].action.tolist() == [0.0] * 4, "the held action is released at the new episode"


def test_an_env_that_cannot_reset_after_a_failure_raises_env_reset_error() -> None:
    """The sim cannot go on: the error names the sim and the cause, for the node's exit line."""
    core = faulty_core(1, Fault.RAISE_AFTER, resets_fail=True)
    with pytest.raises(EnvResetError, match=r"fetch_reach_0: env\.reset failed: InjectedFaultError"):
        core.handle_command(command(core))
    assert core.counters.env_failures == 1


@pytest.mark.parametrize("path", ["reset_request", "timeout_truncation", "episode_end"])
def test_every_reset_path_raises_env_reset_error_when_the_env_cannot_reset(path: str) -> None:
    core = faulty_core(1, Fault.NAN_REWARD, resets_fail=True, timeout_policy=TimeoutPolicy.TRUNCATE,
                       max_timeout_republish=0, max_episode_steps=2)  # fmt: skip
    assert isinstance(core.env, FaultyEnv)
    core.env.failed = True  # from now on every reset fails; no step has failed
    with pytest.raises(EnvResetError):
        if path == "reset_request":
            core.reset()
        elif path == "timeout_truncation":
            core.on_timeout()
        else:
            core.env.fail_at = 0  # no step fails
            core.handle_command(command(core))
            core.handle_command(command(core))  # closes the episode: the reset raises


def test_a_first_reset_that_fails_raises_env_reset_error_at_construction(monkeypatch: pytest.MonkeyPatch) -> None:
    from pher_sim_node import envs

    real = envs.make_env

    def broken_env(*args: object, **kwargs: object) -> FaultyEnv:
        env = FaultyEnv(real(*args, **kwargs), 1, Fault.RAISE_BEFORE, resets_fail=True)  # type: ignore[arg-type]
        env.failed = True
        return env

    monkeypatch.setattr(envs, "make_env", broken_env)
    with pytest.raises(EnvResetError, match=r"fetch_reach_0: env\.reset failed: InjectedFaultError"):
        SimCore(SimConfig(env_id=ENV_ID))
