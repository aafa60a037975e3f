"""PolicyCore without ROS: decoding, batching, warm-up, eval rounds, throttle, weight rejection."""

from __future__ import annotations

import array
import math
import subprocess
import sys

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float64MultiArray

from pher_learner_node.agent.policy import ActorPolicy
from pher_learner_node.config import LearnerConfig, NetworkConfig
from pher_learner_node.episode import EpisodeDims
from pher_learner_node.policy.core import PolicyCore, PolicyMode, RejectReason
from pher_learner_node.policy.numpy_actor import NumpyActor
from pher_msgs_py import EnvSpec, JointCommand, StepRecord, WeightsPayload
from pher_msgs_py.ros_messages import to_msg
from pher_msgs_py.weights import INCARNATION_KEY
from tests.pher_learner_node.policy.records import record, spec

DIMS = EpisodeDims(10, 3, 4)
CONFIG = LearnerConfig(network=NetworkConfig(hidden_size=16, hidden_layers=2))


def trained_payload(version: int = 1, seed: int = 3, **metadata: int) -> WeightsPayload:
    """A payload of a differently initialised actor with non-trivial normalizer stats."""
    import torch

    torch.manual_seed(seed)
    policy = ActorPolicy(CONFIG.network, DIMS, CONFIG.exploration)
    tensors = {f"actor.{k}": v.numpy().copy() for k, v in policy.actor.state_dict().items()}
    rng = np.random.default_rng(seed)
    tensors["observation_normalizer.mean"] = rng.normal(size=10)
    tensors["observation_normalizer.std"] = rng.uniform(0.5, 2.0, 10)
    tensors["goal_normalizer.mean"] = rng.normal(size=3)
    tensors["goal_normalizer.std"] = rng.uniform(0.5, 2.0, 3)
    return WeightsPayload(version, tensors, dict(metadata))


def make_core(train: int = 1, evaluation: int = 0, backlog: int = 0) -> PolicyCore:
    core = PolicyCore(CONFIG, seed=0, max_backlog_episodes=backlog)
    for i in range(train):
        core.add_sim(spec(f"train_{i}"), PolicyMode.TRAIN)
    for i in range(evaluation):
        core.add_sim(spec(f"eval_{i}"), PolicyMode.EVAL)
    return core


def _bad_messages() -> dict[str, object]:
    good = to_msg(record(1, 2))
    wrong_label = to_msg(record(1, 2))
    wrong_label.layout.dim[2].label = "obs"
    nan = to_msg(record(1, 2))
    values = np.frombuffer(nan.data, dtype=np.float64).copy()
    values[3] = math.nan
    nan.data = array.array("d", values.tobytes())
    fractional = to_msg(record(1, 2))
    values = np.frombuffer(fractional.data, dtype=np.float64).copy()
    values[0] = 1.5
    fractional.data = array.array("d", values.tobytes())
    short = to_msg(record(1, 2))
    short.data = array.array("d", bytes(short.data)[:-8])
    other_env = StepRecord(1, 2, np.zeros(25), np.zeros(3), np.zeros(3), np.zeros(4), 0.0, False, False, False)
    return {"wrong_label": wrong_label, "nan": nan, "fractional_episode": fractional, "short": short,
            "other_sizes": to_msg(other_env), "good": good}  # fmt: skip


@pytest.mark.parametrize("name", ["wrong_label", "nan", "fractional_episode", "short", "other_sizes"])
def test_malformed_step_is_counted_and_never_answered(name: str) -> None:
    core = make_core()
    core.on_step("train_0", _bad_messages()[name], 0.0)
    assert core.act_pending() == []
    assert core.counters.rejected[RejectReason.MALFORMED_STEP] == 1


def test_unknown_sim_and_done_records_are_not_answered() -> None:
    core = make_core()
    core.on_step("nobody", to_msg(record(0, 0)), 0.0)
    core.on_step("train_0", to_msg(record(0, 50, done=True)), 0.0)
    assert core.act_pending() == []
    assert core.counters.rejected[RejectReason.UNKNOWN_SIM] == 1
    assert core.counters.training_episodes_finished == 1


def test_several_waiting_sims_are_answered_in_one_batch_each_with_its_own_ids() -> None:
    core = make_core(train=3)
    for i in range(3):
        core.on_step(f"train_{i}", to_msg(record(i, 4 + i, seed=i)), 0.0)
    commands = core.act_pending()
    assert core.counters.batches == 1 and core.stats().mean_batch_size == 3.0
    decoded = {sim: JointCommand.from_msg(message, 4) for sim, message, _ in commands}
    assert {sim: (c.episode, c.step) for sim, c in decoded.items()} == {f"train_{i}": (i, 4 + i) for i in range(3)}
    assert all(np.all(np.abs(c.action) <= 1.0) for c in decoded.values())


def test_warm_up_actions_are_uniform_random_until_weights_arrive() -> None:
    core = make_core()
    actions = []
    for step in range(400):
        core.on_step("train_0", to_msg(record(0, step)), 0.0)
        actions.append(JointCommand.from_msg(core.act_pending()[0][1], 4).action)
    stacked = np.stack(actions)
    assert stacked.min() >= -1.0 and stacked.max() <= 1.0
    assert abs(stacked.mean()) < 0.1 and 0.28 < stacked.var() < 0.39  # U[-1, 1]: mean 0, variance 1/3
    assert core.train_actor is None


def test_numpy_actor_equals_the_torch_actor() -> None:
    policy = ActorPolicy(CONFIG.network, DIMS, CONFIG.exploration)
    policy.load_tensors(trained_payload().tensors)
    rng = np.random.default_rng(1)
    observation, goal = rng.normal(size=(64, 10)) * 3, rng.normal(size=(64, 3)) * 3
    expected = policy.act(observation, goal, explore=False)
    np.testing.assert_allclose(NumpyActor.from_policy(policy)(observation, goal), expected, atol=2e-6)


def test_serialized_records_and_commands_act_exactly_like_messages() -> None:
    """The policy node's raw path (CDR bytes in, CDR bytes out) gives the same commands, exploration included."""
    by_message, by_bytes = make_core(), make_core()
    for core in (by_message, by_bytes):
        assert core.load_payload(trained_payload())
    for step in range(20):
        message = to_msg(record(0, step, seed=step))
        by_message.on_step("train_0", message, 0.0)
        by_bytes.on_step("train_0", serialize_message(message), 0.0)
        ((_, expected, _),) = by_message.act_pending()
        ((_, raw, _),) = by_bytes.act_pending(serialized=True)
        assert isinstance(raw, bytes)
        ours = JointCommand.from_msg(deserialize_message(raw, Float64MultiArray), 4)
        reference = JointCommand.from_msg(expected, 4)
        assert (ours.episode, ours.step, ours.action.tobytes()) == (0, step, reference.action.tobytes())


def _eval_action(core: PolicyCore, sim: str = "eval_0", episode: int = 0) -> np.ndarray:
    core.on_step(sim, to_msg(record(episode, 3)), 0.0)
    ((_, message, _),) = core.act_pending()
    return JointCommand.from_msg(message, 4).action


def _open_round(core: PolicyCore, payload: WeightsPayload, episode: int = 0, sim: str = "eval_0") -> None:
    assert core.load_payload(payload)
    core.on_step(sim, to_msg(record(episode, 0)), 0.0)
    core.act_pending()


def test_eval_mode_is_deterministic_and_uses_the_round_snapshot() -> None:
    core = make_core(train=1, evaluation=1)
    _open_round(core, trained_payload(1, seed=3, eval_round=1, eval_episodes=5))
    first = _eval_action(core)
    assert np.array_equal(first, _eval_action(core))
    policy = ActorPolicy(CONFIG.network, DIMS, CONFIG.exploration)
    policy.load_tensors(trained_payload(1, seed=3).tensors)
    rec = record(0, 3)
    np.testing.assert_allclose(first, policy.act(rec.observation, rec.desired_goal, explore=False)[0], atol=2e-6)
    # newer weights without a new round change the training actor, not the round's snapshot
    assert core.load_payload(trained_payload(2, seed=4, eval_round=1, eval_episodes=5))
    assert np.array_equal(first, _eval_action(core))


@pytest.mark.parametrize("corruption", ["crc", "labels", "truncated", "shape_mismatch", "missing_tensor"])
def test_bad_weights_are_rejected_and_the_last_good_ones_kept(corruption: str) -> None:
    core = make_core(train=1, evaluation=1)
    _open_round(core, trained_payload(1, seed=3, eval_round=1, eval_episodes=5))
    before = _eval_action(core)
    good = trained_payload(2, seed=5, eval_round=2, eval_episodes=5)
    if corruption == "shape_mismatch":
        other = LearnerConfig(network=NetworkConfig(hidden_size=8, hidden_layers=2))
        policy = ActorPolicy(other.network, DIMS, other.exploration)
        tensors = {f"actor.{k}": v.numpy().copy() for k, v in policy.actor.state_dict().items()}
        tensors.update({k: v for k, v in good.tensors.items() if not k.startswith("actor.")})
        message = to_msg(WeightsPayload(2, tensors, dict(good.metadata)))
    elif corruption == "missing_tensor":
        tensors = {k: v for k, v in good.tensors.items() if k != "goal_normalizer.std"}
        message = to_msg(WeightsPayload(2, tensors, dict(good.metadata)))
    else:
        message = to_msg(good)
        raw = bytearray(bytes(message.data))
        if corruption == "crc":
            raw[-3] ^= 0xFF
            message.data = array.array("B", bytes(raw))
        elif corruption == "labels":
            message.layout.dim[0].label = "header"
        else:
            message.data = array.array("B", bytes(raw[:-10]))
    assert not core.on_weights(message)
    assert core.counters.weights_rejected == 1 and core.counters.weights_version == 1
    assert core.eval_round == 1
    assert np.array_equal(before, _eval_action(core))
    assert core.on_weights(to_msg(good))  # a later good payload is loaded again
    assert core.counters.weights_version == 2


def test_eval_episodes_run_only_inside_rounds_and_count_at_step_zero() -> None:
    core = make_core(train=0, evaluation=1)
    core.on_step("eval_0", to_msg(record(0, 0)), 0.0)
    assert core.act_pending() == [] and "eval_0" in core.held  # no round yet: the sim waits
    assert core.load_payload(trained_payload(1, eval_round=1, eval_episodes=2))
    assert [c[0] for c in core.act_pending()] == ["eval_0"]  # the held step 0 is released
    core.on_step("eval_0", to_msg(record(0, 0)), 0.0)  # a republish of the admitted step 0
    core.on_step("eval_0", to_msg(record(0, 1)), 0.0)
    assert len(core.act_pending()) == 1 and core.eval_remaining == 1
    core.on_step("eval_0", to_msg(record(0, 50, done=True)), 0.0)
    core.on_step("eval_0", to_msg(record(1, 0)), 0.0)
    assert len(core.act_pending()) == 1 and core.eval_remaining == 0
    core.on_step("eval_0", to_msg(record(2, 0)), 0.0)
    assert core.act_pending() == []  # round exhausted: held
    core.on_step("eval_0", to_msg(record(7, 5)), 0.0)
    assert core.act_pending() == []  # steps of an episode that was never admitted
    assert core.load_payload(trained_payload(2, eval_round=1, eval_episodes=2))
    assert core.act_pending() == []  # same round id: nothing new admitted
    assert core.load_payload(trained_payload(3, eval_round=2, eval_episodes=1))
    assert len(core.act_pending()) == 1


def test_throttle_holds_new_training_episodes_while_the_learner_lags() -> None:
    core = make_core(train=1, backlog=2)
    assert core.load_payload(trained_payload(1, backlog_episodes=0), now_s=0.0)
    for episode in range(2):
        core.on_step("train_0", to_msg(record(episode, 0)), 0.1)
        assert len(core.act_pending()) == 1
        core.on_step("train_0", to_msg(record(episode, 50, done=True)), 0.1)
    core.on_step("train_0", to_msg(record(2, 0)), 0.2)
    assert core.act_pending() == [] and core.throttled()
    core.on_step("train_0", to_msg(record(1, 7)), 0.3)  # mid-episode records are always answered
    assert len(core.act_pending()) == 1
    assert core.load_payload(trained_payload(2, backlog_episodes=1), now_s=0.4)  # the learner caught up
    assert [sim for sim, _, _ in core.act_pending()] == ["train_0"]


def test_throttle_gives_up_without_news_from_the_learner() -> None:
    """Episodes the learner never received (it was not listening yet) must not stall the run."""
    core = make_core(train=1, backlog=1)
    assert core.load_payload(trained_payload(1, backlog_episodes=5), now_s=10.0)
    core.on_step("train_0", to_msg(record(0, 0)), 11.0)
    assert core.act_pending() == []
    core.on_step("train_0", to_msg(record(0, 0)), 12.5)  # the sim republishes after its timeout
    assert len(core.act_pending()) == 1


def test_a_training_episode_starts_only_on_a_sim_a_learner_listens_to() -> None:
    """``learner_listening`` (wait_for_learner): step 0 of a sim outside the set is held, mid-episode records
    and eval sims are answered, and the held step 0 is released once the sim joins the set. Before, episodes
    acted before the learner subscribed, or while it was respawned, were lost without being counted."""
    core = make_core(train=2, evaluation=1)
    assert core.load_payload(trained_payload(1, eval_round=1, eval_episodes=1), now_s=0.0)
    core.learner_listening = {"train_1"}
    for sim in ("train_0", "train_1", "eval_0"):
        core.on_step(sim, to_msg(record(0, 0)), 0.1)
    assert sorted(sim for sim, _, _ in core.act_pending()) == ["eval_0", "train_1"]
    assert core.counters.held_step0 == 1 and list(core.held) == ["train_0"]
    core.on_step("train_1", to_msg(record(0, 7)), 0.2)  # an episode under way goes on, whatever the set says
    core.learner_listening = set()
    core.on_step("train_1", to_msg(record(0, 8)), 0.3)
    assert [sim for sim, _, _ in core.act_pending()] == ["train_1"]
    core.learner_listening = {"train_0"}
    core.release_held()
    assert [sim for sim, _, _ in core.act_pending()] == ["train_0"]
    core.learner_listening = None  # the default: never wait
    core.on_step("train_1", to_msg(record(1, 0)), 0.4)
    assert [sim for sim, _, _ in core.act_pending()] == ["train_1"]


def test_sims_with_other_sizes_or_bounds_are_refused() -> None:
    core = make_core()
    other = EnvSpec(sim_id="push", env_id="FetchPush-v4", seed=0, observation_size=25, goal_size=3, action_size=4,
                    action_names=("a", "b", "c", "d"), action_low=(-1.0,) * 4, action_high=(1.0,) * 4,
                    max_episode_steps=50, dt=0.04)  # fmt: skip
    with pytest.raises(ValueError, match="sizes"):
        core.add_sim(other, PolicyMode.TRAIN)


def test_latency_statistics() -> None:
    core = make_core()
    for i in range(100):
        core.record_latency(0.0, (i + 1) * 1e-4)
    stats = core.stats()
    assert stats.latency_mean_ms == pytest.approx(5.05)
    assert stats.latency_p99_ms == pytest.approx(9.901, abs=1e-3)


def test_no_new_training_episodes_once_the_learner_is_done() -> None:
    core = make_core(train=1, evaluation=1)
    assert core.load_payload(trained_payload(1, training_done=1, eval_round=5, eval_episodes=1))
    core.on_step("train_0", to_msg(record(0, 0)), 0.0)
    core.on_step("eval_0", to_msg(record(0, 0)), 0.0)
    assert [sim for sim, _, _ in core.act_pending()] == ["eval_0"]  # the last evaluation still runs


def _with_incarnation(payload: WeightsPayload, incarnation_ns: int) -> WeightsPayload:
    return WeightsPayload(payload.version, payload.tensors, {**payload.metadata, INCARNATION_KEY: incarnation_ns})


def test_a_replayed_or_older_payload_is_rejected_as_stale_and_a_respawned_learner_is_not() -> None:
    """Payloads order by (incarnation_ns, version), and only a strictly newer one loads, so a replayed (or late)
    validly signed payload never rolls the actor back, while a respawned learner's payloads do load."""
    core = make_core(train=1)
    first = _with_incarnation(trained_payload(5, seed=3), 1_000)
    assert core.load_payload(first)
    loaded = core.train_actor
    replayed = _with_incarnation(trained_payload(3, seed=4), 1_000)
    assert not core.load_payload(replayed)
    assert core.counters.rejected[RejectReason.STALE_WEIGHTS] == 1 and core.counters.weights_version == 5
    assert core.train_actor is loaded  # the loaded actor is kept
    assert not core.load_payload(first)  # the loaded payload again (replayed) does not load again either
    # a respawned learner resumes an older checkpoint's version, but its incarnation is newer
    respawned = _with_incarnation(trained_payload(2, seed=5), 2_000)
    assert core.load_payload(respawned) and core.counters.weights_version == 2
    assert not core.load_payload(_with_incarnation(trained_payload(9, seed=6), 1_000))  # the dead learner's
    assert not core.load_payload(trained_payload(50, seed=6))  # no incarnation: orders as 0
    assert core.counters.rejected[RejectReason.STALE_WEIGHTS] == 4 and core.counters.weights_rejected == 4


def test_payload_order_reads_the_incarnation_and_ignores_a_malformed_one() -> None:
    payload = trained_payload(7)
    assert payload.order == (0, 7)
    assert _with_incarnation(payload, 123).order == (123, 7)
    assert WeightsPayload(7, payload.tensors, {INCARNATION_KEY: "123"}).order == (0, 7)
    assert WeightsPayload(7, payload.tensors, {INCARNATION_KEY: 1.5}).order == (0, 7)
    message = to_msg(_with_incarnation(payload, 1_765_000_000_000_000_000))
    assert WeightsPayload.from_msg(message).order == (1_765_000_000_000_000_000, 7)  # survives the wire


def test_the_training_policy_path_never_imports_torch() -> None:
    """The policy node acts, validates and loads weights with numpy alone: a fresh interpreter that builds
    a core, acts in warm-up, loads a payload made of plain numpy arrays and acts again has no torch."""
    script = """
import sys
import numpy as np
from pher_learner_node.agent.actor_tensors import actor_tensor_manifest
from dataclasses import replace
from pher_learner_node.config import NetworkConfig
from pher_learner_node.episode import EpisodeDims
from pher_learner_node.policy.core import PolicyCore, PolicyMode
from pher_learner_node.policy.node import ACTING_DEFAULTS
from pher_msgs_py import EnvSpec, StepRecord, WeightsPayload
from pher_msgs_py.ros_messages import to_msg
from tests.pher_learner_node.policy.records import record, spec
config = replace(ACTING_DEFAULTS, network=NetworkConfig(hidden_size=16, hidden_layers=2))
core = PolicyCore(config, seed=0)
core.add_sim(spec("train_0"), PolicyMode.TRAIN)
rng = np.random.default_rng(0)
manifest = actor_tensor_manifest(config.network, EpisodeDims(10, 3, 4))
tensors = {n: (rng.uniform(0.5, 1.5, s) if "std" in n else rng.normal(size=s)).astype(d) for n, (s, d) in manifest.items()}
core.on_step("train_0", to_msg(record(0, 0)), 0.0)
assert len(core.act_pending()) == 1
assert core.load_payload(WeightsPayload(1, tensors, {}))
core.on_step("train_0", to_msg(record(0, 1)), 0.0)
assert len(core.act_pending()) == 1 and core.counters.weights_loaded == 1
assert "torch" not in sys.modules, sorted(m for m in sys.modules if m.startswith("torch"))[:5]
print("ok")
"""
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 0 and result.stdout.strip() == "ok", result.stdout + result.stderr


def test_a_batch_of_decoded_records_is_acted_on_as_the_same_records_one_by_one() -> None:
    """Records of a step batch (on_decoded) get the actions their per-sim messages (on_step) would, in one
    actor batch; act_pending_actions gives what act_pending encodes."""
    from pher_msgs_py.fast_codec import DecodedStep

    records = {f"train_{i}": record(2, 7, seed=i) for i in range(3)}
    by_message, by_batch = make_core(train=3), make_core(train=3)
    for core in (by_message, by_batch):
        core.load_payload(trained_payload())
    for sim_id, step_record in records.items():
        by_message.on_step(sim_id, to_msg(step_record), 1.0)
        by_batch.on_decoded(sim_id, DecodedStep.from_record(step_record), 1.0)
    by_batch.on_decoded("unknown_sim", DecodedStep.from_record(records["train_0"]), 1.0)
    assert by_batch.counters.rejected[RejectReason.UNKNOWN_SIM] == 1
    messages = {sim_id: JointCommand.from_msg(m) for sim_id, m, _ in by_message.act_pending()}  # type: ignore[arg-type]
    actions = by_batch.act_pending_actions()
    assert by_batch.counters.batches == 1 and by_batch.counters.batch_rows == 3 and by_batch.counters.commands_sent == 3
    assert sorted(view.sim_id for view, _ in actions) == sorted(records)
    for view, action in actions:
        assert (view.episode, view.step) == (2, 7)
        assert action.tolist() == messages[view.sim_id].action.tolist()
    assert by_batch.act_pending_actions() == []
