"""PolicyCore.serve_fixed (the standalone node's core) without ROS: every eval episode admitted with no
learner round, the fixed actor's deterministic actions, weights payloads ignored."""

from __future__ import annotations

import numpy as np

from pher_learner_node.policy.core import PolicyCore, PolicyMode
from pher_msgs_py import JointCommand
from pher_msgs_py.ros_messages import to_msg
from tests.pher_learner_node.policy.test_core import CONFIG, record, spec, trained_payload


def fixed_actor(observation: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """A deterministic, input-dependent stand-in for a policy file's actor."""
    return np.tanh(np.concatenate([observation[:, :2], goal[:, :2]], axis=1)).astype(np.float32)


def test_every_episode_of_every_sim_is_answered_by_the_fixed_actor() -> None:
    core = PolicyCore(CONFIG, seed=0)
    core.serve_fixed(fixed_actor)
    for sim_id in ("a", "b"):
        core.add_sim(spec(sim_id), PolicyMode.EVAL)
    sent = []
    for episode in range(3):  # no eval round was ever requested: still admitted
        for sim_id in ("a", "b"):
            core.on_step(sim_id, to_msg(record(episode, 0, seed=ord(sim_id))), 0.0)
            core.on_step(sim_id, to_msg(record(episode, 0, seed=ord(sim_id))), 0.0)  # republished step 0
        sent += core.act_pending()
    assert len(sent) == 6 and core.counters.eval_episodes_admitted == 6 and core.counters.held_step0 == 0
    for sim_id, message, _ in sent:
        command = JointCommand.from_msg(message, 4)
        step0 = record(command.episode, 0, seed=ord(sim_id))
        expected = fixed_actor(step0.observation[None], step0.desired_goal[None])[0].astype(np.float64)
        np.testing.assert_array_equal(command.action, expected)


def test_weights_payloads_are_ignored_in_standalone_mode() -> None:
    core = PolicyCore(CONFIG, seed=0)
    core.serve_fixed(fixed_actor)
    core.add_sim(spec("a"), PolicyMode.EVAL)
    assert core.on_weights(to_msg(trained_payload(eval_round=1, eval_episodes=1))) is False
    assert core.eval_actor is fixed_actor and core.counters.weights_loaded == 0
