"""A real pher_sim_node process stepping several envs through one step batch and one command batch (real DDS,
real MuJoCo): the streams equal local replays, each env keeps its own lockstep, timeouts and reset, and a bad
batch is rejected whole."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable, Set
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from pher_msgs_py import EnvSpec, JointCommand, batch, qos_profiles, topics
from pher_msgs_py.batch_codec import RawCommandBatchCodec, RawStepBatchCodec
from pher_msgs_py.fast_codec import DecodedStep
from pher_msgs_py.ros_messages import to_msg
from pher_sim_node import envs  # noqa: F401 - registers the gymnasium-robotics envs for the local replays
from pher_sim_node.gym_client import RemoteSimError, RosGoalEnv
from tests.harness.processes import NodeProcess, spin_until, wait_for_publishers

pytestmark = [pytest.mark.dds, pytest.mark.timeout(120)]
SIMS = ["bat_0", "bat_1", "bat_2"]


class BatchClient:
    """The test's side of one batch: specs, the step batches (raw), and a command batch publisher."""

    def __init__(self, node: Any, batch_id: str, sims: list[str]) -> None:
        self.node, self.sims = node, sims
        self.specs: dict[str, EnvSpec] = {}
        self.batches: list[bytes] = []
        self.diagnostics: dict[str, dict[str, str]] = {}
        for sim in sims:
            node.create_subscription(String, topics.spec_topic(sim),
                                     lambda m, s=sim: self.specs.__setitem__(s, EnvSpec.from_msg(m)), qos_profiles.LATCHED_QOS)  # fmt: skip
        node.create_subscription(Float64MultiArray, topics.step_batch_topic(batch_id), self.batches.append,
                                 qos_profiles.STEP_QOS, raw=True)  # fmt: skip
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS_TOPIC, self._on_diagnostics, 10)
        self.publisher = node.create_publisher(
            Float64MultiArray, topics.command_batch_topic(batch_id), qos_profiles.COMMAND_QOS
        )
        self.steps: RawStepBatchCodec | None = None
        self.commands = RawCommandBatchCodec([(sim, 4) for sim in sims])

    def _on_diagnostics(self, message: DiagnosticArray) -> None:
        for status in message.status:
            self.diagnostics[status.hardware_id] = {kv.key: kv.value for kv in status.values}

    def ready(self, timeout: float) -> None:
        assert spin_until(self.node, lambda: len(self.specs) == len(self.sims) and bool(self.batches), timeout)
        self.steps = RawStepBatchCodec([(sim, self.specs[sim].sizes) for sim in self.sims])

    def next_batch(
        self, timeout: float = 10.0, skip: Set[tuple[int, int, int]] = frozenset()
    ) -> list[tuple[int, DecodedStep]]:
        """The next step batch, passing over any whose every record's ``(env, episode, step)`` is in ``skip``."""
        assert self.steps is not None
        steps = self.steps
        taken: list[list[tuple[int, DecodedStep]]] = []

        def fresh() -> bool:
            while self.batches and not taken:
                records = steps.records(self.batches.pop(0))
                if not {(i, d.episode, d.step) for i, d in records} <= skip:
                    taken.append(records)
            return bool(taken)

        spin_until(
            self.node, fresh, timeout, "a step batch" + (f" other than republished {sorted(skip)}" if skip else "")
        )
        return taken[0]

    def answer(self, records: list[tuple[int, DecodedStep]], actions: dict[int, np.ndarray]) -> None:
        current = {i: d for i, d in records if not d.done}
        self.publisher.publish(self.commands.encode([(i, current[i].episode, current[i].step, actions[i])
                                                     for i in sorted(current) if i in actions]))  # fmt: skip


def start_batch(spawn: Callable[..., NodeProcess], batch_id: str, seed: int, **parameters: object) -> NodeProcess:
    args = [sys.executable, "-m", "pher_sim_node", "--ros-args", "-p", "env_id:=FetchReach-v4",
            "-p", f"sim_id:={batch_id}", "-p", f"seed:={seed}", "-p", f"batch_sim_ids:=[{','.join(SIMS)}]"]  # fmt: skip
    for key, value in parameters.items():
        args += ["-p", f"{key}:={value}"]
    return spawn(args, batch_id)


def test_batched_envs_equal_local_replays_and_close_episodes_in_one_round(spawn: Any, ros_node: Any) -> None:
    """Env j of a batch seeded s is the env a single sim seeded s + j would step, bit for bit, for two episodes."""
    seed = 11
    process = start_batch(spawn, "bat_b0", seed)
    wait_for_publishers(ros_node, [topics.step_batch_topic("bat_b0")], 60.0, [process])
    client = BatchClient(ros_node, "bat_b0", SIMS)
    client.ready(60.0)
    assert {sim: (spec.batch, spec.seed) for sim, spec in client.specs.items()} == {
        sim: ("bat_b0", seed + j) for j, sim in enumerate(SIMS)}  # fmt: skip
    local = [gym.make("FetchReach-v4") for _ in SIMS]
    expected = [env.reset(seed=seed + j)[0] for j, env in enumerate(local)]
    rng = np.random.default_rng(3)
    seen: dict[int, tuple[int, int]] = {}

    def fresh() -> list[tuple[int, DecodedStep]]:
        """The next batch that moves an env (the matched-subscriber republish of step 0 may come twice)."""
        while True:
            records = client.next_batch()
            if any((d.episode, d.step) > seen.get(i, (-1, -1)) for i, d in records):
                for i, d in records:
                    seen[i] = max(seen.get(i, (-1, -1)), (d.episode, d.step))
                return records

    records = fresh()
    episode_ends = 0
    for _round in range(2 * 50):
        by_sim: dict[int, list[DecodedStep]] = {}
        for index, decoded in records:
            by_sim.setdefault(index, []).append(decoded)
        assert sorted(by_sim) == [0, 1, 2], "every env moves in every round"
        if any(len(v) == 2 for v in by_sim.values()):
            assert all(len(v) == 2 and v[0].truncated and v[1].step == 0 for v in by_sim.values()), by_sim
            episode_ends += 1
            for index, decoded_list in by_sim.items():  # the closing record is the last step's
                assert decoded_list[0].observation.tobytes() == expected[index]["observation"].tobytes()
            expected = [env.reset()[0] for env in local]  # the episode closed and the next one began
        for index, decoded_list in by_sim.items():
            current = decoded_list[-1]
            assert current.observation.tobytes() == expected[index]["observation"].tobytes(), (_round, index)
            assert current.desired_goal.tobytes() == expected[index]["desired_goal"].tobytes(), (_round, index)
        actions = {i: rng.uniform(-1, 1, 4) for i in range(3)}
        client.answer(records, actions)
        for i, env in enumerate(local):
            expected[i] = env.step(actions[i])[0]
        records = fresh()
    assert episode_ends == 1


def test_each_env_times_out_alone_a_bad_batch_is_rejected_whole_and_resets_are_per_env(
    spawn: Any, ros_node: Any
) -> None:
    # A step timeout well above this client's answer latency on a loaded 2-core machine: envs 0 and 1 are answered
    # long before env 2's step 0 times out, so env 2's republish is a batch of its own, before theirs.
    process = start_batch(spawn, "bat_b1", 5, step_timeout_s=1.5, diagnostics_period_s=0.2)
    wait_for_publishers(ros_node, [topics.step_batch_topic("bat_b1")], 60.0, [process])
    client = BatchClient(ros_node, "bat_b1", SIMS)
    client.ready(60.0)
    records = client.next_batch()
    # Only envs 0 and 1 are answered: they step; env 2 waits and republishes its step alone after its timeout.
    start = {i: d for i, d in records}
    client.answer(records, {0: np.zeros(4), 1: np.zeros(4)})
    moved = client.next_batch(skip={(i, d.episode, d.step) for i, d in records})  # not a republish of the start
    assert [(i, d.step) for i, d in moved] == [(0, start[0].step + 1), (1, start[1].step + 1)]
    republished = client.next_batch(timeout=5.0)
    assert [(i, d.episode, d.step) for i, d in republished] == [(2, start[2].episode, start[2].step)]
    # A batch with one NaN action is rejected whole: no env steps, the rejection is counted per batch.
    bad = to_msg(batch.encode_commands([(SIMS[0], JointCommand(start[0].episode, start[0].step + 1, np.zeros(4))),
                                 (SIMS[2], JointCommand(start[2].episode, start[2].step, np.zeros(4)))]))  # fmt: skip
    values = list(bad.data)
    values[-1] = float("nan")
    bad.data = values
    client.batches.clear()
    client.publisher.publish(serialize_message(bad))
    assert spin_until(ros_node, lambda: client.diagnostics.get("bat_b1", {}).get("rejected_batches_non_finite") == "1",
                      10.0), client.diagnostics.get("bat_b1")  # fmt: skip
    applied = {sim: int(client.diagnostics[sim]["commands_applied"]) for sim in SIMS}
    assert applied == {SIMS[0]: 1, SIMS[1]: 1, SIMS[2]: 0}
    # A reset of one env restarts only that env: its new episode's step 0, in a batch of its own.
    reset = ros_node.create_client(Trigger, topics.reset_service(SIMS[1]))
    assert reset.wait_for_service(timeout_sec=10.0)
    future = reset.call_async(Trigger.Request())
    client.batches.clear()
    assert spin_until(ros_node, future.done, 10.0) and future.result().success
    assert spin_until(ros_node, lambda: any(b for b in client.batches), 5.0)
    found = [records for records in (client.steps.records(raw) for raw in client.batches) if records[0][0] == 1]  # type: ignore[union-attr]
    assert found and [(i, d.episode, d.step) for i, d in found[0]] == [(1, start[1].episode + 1, 0)]
    # RosGoalEnv drives a sim of its own process: a batched one is refused with a clear error
    with pytest.raises(RemoteSimError, match="stepped by the batch process bat_b1"):
        RosGoalEnv(SIMS[0], context=ros_node.context)


@pytest.mark.parametrize(
    ("batch_sims", "message"),
    [("[bat_b9, bat_1]", "must differ from batch_sim_ids"), ("[bat_0, bat_0]", "repeats a sim id"),
     ("[Bad-Sim]", "parameter batch_sim_ids: sim_id 'Bad-Sim' must match")],
)  # fmt: skip
def test_bad_batch_parameters_fail_with_one_clear_line(batch_sims: str, message: str) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "pher_sim_node", "--ros-args", "-p", "env_id:=FetchReach-v4", "-p", "sim_id:=bat_b9",
         "-p", f"batch_sim_ids:={batch_sims}"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert result.returncode == 2, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and message in lines[0], result.stderr


def test_free_running_batch_ticks_every_env_in_one_batch_and_holds_each_envs_command(spawn: Any, ros_node: Any) -> None:
    """Free-running (SimShell's loop with the batch's tick): every tick moves every env, in one step batch; a
    command for env 1's newest step is held by env 1 alone, from the next tick on."""
    # Diagnostics every 0.1 s: the test waits for the report that the command was accepted, and with the default 1 s
    # that wait could outlast the rest of the episode, leaving no record of it to check
    process = start_batch(spawn, "bat_fr", 3, mode="free_running", rate_hz=40.0, diagnostics_period_s=0.1)
    wait_for_publishers(ros_node, [topics.step_batch_topic("bat_fr")], 60.0, [process])
    client = BatchClient(ros_node, "bat_fr", SIMS)
    client.ready(60.0)
    client.batches.clear()
    ticks = [client.next_batch() for _ in range(5)]
    # (a tick that ends an episode carries each env's closing record and its next step 0)
    assert all({i for i, _ in records} == {0, 1, 2} for records in ticks), "every env moves in every tick"
    assert all(d.action.tolist() == [0.0] * 4 for records in ticks for _, d in records)
    while True:  # early in an episode, so that the held action shows before the episode ends
        latest = {i: d for i, d in client.next_batch()}
        if 2 <= latest[1].step <= 10:
            break
    held = np.array([0.25, -0.5, 0.75, -1.0])
    client.publisher.publish(client.commands.encode([(1, latest[1].episode, latest[1].step, held)]))
    assert spin_until(ros_node, lambda: client.diagnostics.get(SIMS[1], {}).get("commands_accepted") == "1", 5.0)
    client.batches.clear()
    after = [client.next_batch() for _ in range(3)]
    actions = {i: d.action.tolist() for records in after for i, d in records if d.episode == latest[i].episode}
    assert actions == {0: [0.0] * 4, 1: held.tolist(), 2: [0.0] * 4}, actions
    assert process.stop() == 0
