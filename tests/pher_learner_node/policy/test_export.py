"""Policy files: pher-export writes an ONNX graph + sidecar that onnxruntime runs exactly like the numpy policy;
files that do not match a sim, are tampered with, or are not ours are refused without unpickling anything."""

from __future__ import annotations

import dataclasses
import json
import pickle
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from pher_learner_node.policy.export import export_checkpoint, export_onnx, main
from pher_learner_node.policy.file import (
    OnnxActor,
    PolicyFileError,
    PolicyInfo,
    load_policy_file,
    policy_from_checkpoint,
    sha256_of,
    sidecar_path,
)
from pher_learner_node.policy.numpy_actor import NumpyActor
from pher_learner_node.training.rollout import LockstepEnvs
from pher_msgs_py import EnvSpec
from pher_msgs_py.topics import CONTRACT_VERSION

REPOSITORY = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def exported(short_checkpoint: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("export") / "policy.onnx"
    export_checkpoint(short_checkpoint, out)
    return out


def recorded_inputs(actor: NumpyActor, episodes: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Observations and goals of real FetchReach episodes driven by the policy itself."""
    envs = LockstepEnvs("FetchReach-v4", list(range(100, 100 + episodes)))
    try:
        batch, _ = envs.run(lambda o, g: actor(o, g))
    finally:
        envs.close()
    observation = np.concatenate([e.observation for e in batch])
    goal = np.concatenate([np.concatenate([e.desired_goal, e.desired_goal[-1:]]) for e in batch])
    return observation, goal


def test_onnxruntime_equals_the_numpy_and_torch_policy_on_recorded_observations(
    short_checkpoint: Path, exported: Path
) -> None:
    policy, _, _ = policy_from_checkpoint(short_checkpoint)
    numpy_actor = NumpyActor.from_policy(policy)
    observation, goal = recorded_inputs(numpy_actor)
    assert observation.shape == (4 * 51, 10) and goal.shape == (4 * 51, 3)
    onnx_actor = load_policy_file(exported).actor
    expected = numpy_actor(observation, goal)
    actions = onnx_actor(observation, goal)
    assert actions.dtype == np.float32 and actions.shape == (4 * 51, 4)
    np.testing.assert_allclose(actions, expected, rtol=0, atol=2e-6)  # float32 rounding
    np.testing.assert_allclose(actions, policy.act(observation, goal, explore=False), rtol=0, atol=2e-6)
    np.testing.assert_allclose(onnx_actor(observation[:1], goal[:1]), expected[:1], rtol=0, atol=2e-6)  # batch 1
    # far outside the normalizer's range: the clip is folded into the graph too
    np.testing.assert_allclose(onnx_actor(observation * 100, goal * 100), numpy_actor(observation * 100, goal * 100),
                               rtol=0, atol=2e-6)  # fmt: skip


def test_sidecar_describes_the_file_and_the_run_it_came_from(short_checkpoint: Path, exported: Path) -> None:
    document = json.loads(sidecar_path(exported).read_text())
    assert document["format"] == "pher_policy" and document["format_version"] == 1
    assert document["env_id"] == "FetchReach-v4" and document["contract_version"] == CONTRACT_VERSION
    assert (document["observation_size"], document["goal_size"], document["action_size"]) == (10, 3, 4)
    assert document["action_low"] == [-1.0] * 4 and document["action_high"] == [1.0] * 4
    assert document["observation_clip"] == 5.0 and document["hidden_size"] == 64
    assert document["onnx_sha256"] == sha256_of(exported)
    source = document["source"]
    assert source["checkpoint_sha256"] == sha256_of(short_checkpoint) and source["epoch"] == 1
    assert source["env_steps"] == 400 and source["replay_mode"] == "pher" and source["seed"] == 1


def spec(**changes: object) -> EnvSpec:
    base = {"sim_id": "reach", "env_id": "FetchReach-v4", "seed": 0, "observation_size": 10, "goal_size": 3,
            "action_size": 4, "action_names": ("dx", "dy", "dz", "gripper"), "action_low": (-1.0,) * 4,
            "action_high": (1.0,) * 4, "max_episode_steps": 50, "dt": 0.04}  # fmt: skip
    return EnvSpec(**{**base, **changes})  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("field", "change"),
    [
        ("env_id", {"env_id": "FetchPush-v4"}),
        ("observation_size", {"observation_size": 25}),
        ("goal_size", {"goal_size": 7}),
        (
            "action_size",
            {
                "action_size": 20,
                "action_names": tuple(f"a{i}" for i in range(20)),
                "action_low": (-1.0,) * 20,
                "action_high": (1.0,) * 20,
            },
        ),
        ("action_high", {"action_high": (1.0, 1.0, 1.0, 0.5)}),
    ],
)
def test_a_spec_mismatch_is_refused_naming_the_field(exported: Path, field: str, change: dict) -> None:
    info = load_policy_file(exported).info
    info.check_spec(spec())  # the matching sim passes
    with pytest.raises(PolicyFileError, match=rf"policy {field} is .* but sim reach has"):
        info.check_spec(spec(**change))


def test_another_contract_version_is_refused(exported: Path) -> None:
    info = dataclasses.replace(load_policy_file(exported).info, contract_version=CONTRACT_VERSION + 1)
    with pytest.raises(PolicyFileError, match="policy contract_version is"):
        info.check_spec(spec())


def test_tampered_onnx_missing_sidecar_and_foreign_sidecar_are_refused(exported: Path, tmp_path: Path) -> None:
    tampered = tmp_path / "tampered.onnx"
    tampered.write_bytes(exported.read_bytes() + b"\0")
    sidecar_path(tampered).write_text(sidecar_path(exported).read_text())
    with pytest.raises(PolicyFileError, match="SHA-256"):
        load_policy_file(tampered)
    lonely = tmp_path / "lonely.onnx"
    lonely.write_bytes(exported.read_bytes())
    with pytest.raises(PolicyFileError, match=r"sidecar .* is missing"):
        load_policy_file(lonely)
    sidecar_path(lonely).write_text(json.dumps({"format": "pher_policy", "format_version": 99}))
    with pytest.raises(PolicyFileError, match="format_version 99"):
        load_policy_file(lonely)
    with pytest.raises(PolicyFileError, match="no policy file"):
        load_policy_file(tmp_path / "absent.onnx")


class _Marker:
    """Unpickling this would create a file: proof that a policy file is never unpickled."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self) -> tuple[object, tuple[str]]:
        return (Path.touch, (str(self.path),))  # type: ignore[return-value]


def test_a_pickled_checkpoint_is_never_unpickled(tmp_path: Path) -> None:
    marker = tmp_path / "unpickled"
    evil = tmp_path / "checkpoint.pt"
    torch.save({"schema": "pher_learner_checkpoint", "version": 1, "payload": {"x": _Marker(marker)}}, evil)
    with pytest.raises(PolicyFileError):
        load_policy_file(evil)
    plain = tmp_path / "plain.pt"
    plain.write_bytes(pickle.dumps(_Marker(marker)))
    with pytest.raises(PolicyFileError):
        load_policy_file(plain)
    assert not marker.exists()


def test_a_checkpoint_is_a_policy_file_too(short_checkpoint: Path) -> None:
    loaded = load_policy_file(short_checkpoint)
    assert loaded.kind == "checkpoint" and loaded.info.env_id == "FetchReach-v4"
    assert loaded.sha256 == sha256_of(short_checkpoint)


def test_pher_export_cli_writes_both_files_and_refuses_bad_input(short_checkpoint: Path, tmp_path: Path) -> None:
    out = tmp_path / "cli" / "policy.onnx"
    assert main([str(short_checkpoint), "--out", str(out)]) == 0
    assert out.is_file() and sidecar_path(out).is_file()
    assert PolicyInfo.from_json(sidecar_path(out).read_text(), "sidecar").onnx_sha256 == sha256_of(out)
    script = [sys.executable, str(REPOSITORY / "scripts" / "export_policy.py")]
    cases = (
        ([str(tmp_path / "absent.pt"), "--out", str(out)], "checkpoint .*absent.pt: no such file"),
        ([str(short_checkpoint), "--out", str(tmp_path / "policy.txt")], "must end in .onnx"),
        ([str(short_checkpoint), "--out", "/proc/x/policy.onnx"], "cannot create or write"),
        (
            [str(sidecar_path(out)), "--out", str(tmp_path / "p.onnx")],
            "corrupted or not a torch file: it holds objects other than tensors|not a torch file",
        ),
    )
    # the four refusals are independent processes: started together, their imports overlap
    processes = [subprocess.Popen([*script, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                 for args, _ in cases]  # fmt: skip
    try:
        results = [process.communicate(timeout=120) for process in processes]
    finally:
        for process in processes:
            if process.poll() is None:
                process.kill()
                process.wait()
    for process, (_, stderr), (_, message) in zip(processes, results, cases, strict=True):
        assert process.returncode == 2, stderr
        lines = stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("pher-export: error: "), stderr
        assert re.search(message, lines[0]), lines[0]


def test_a_layer_normed_actor_exports_and_runs_like_the_numpy_and_torch_policy(tmp_path: Path) -> None:
    """``network.layer_norm``: the checkpoint's LayerNorm parameters reach the policy, the numpy actor
    normalizes each hidden layer as the torch actor does, and the ONNX graph (LayerNormalization) as both,
    on real episodes (one short 3x64 epoch, ~5 s)."""
    from pher_learner_node.training.train_local import main as train_local_main

    run = tmp_path / "run"
    assert train_local_main(["--env", "FetchReach-v4", "--num-envs", "2", "--test-episodes", "0",
                             "--network.hidden_size", "64", "--network.layer_norm", "true", "--torch-threads", "1",
                             "--no-progress", "--no-plot", "--seed", "1", "--epochs", "1", "--cycles", "2",
                             "--episodes-per-cycle", "4", "--updates-per-cycle", "10", "--out", str(run)]) == 0  # fmt: skip
    policy, info, _ = policy_from_checkpoint(run / "checkpoint.pt")
    assert policy.network.layer_norm and info.hidden_layers == 3
    assert "actor.net.1.weight" in policy.tensors() and "actor.net.9.weight" in policy.tensors()
    with torch.no_grad():  # γ, β away from their (1, 0) init, so that dropping either would show
        for norm in (module for module in policy.actor.net if isinstance(module, torch.nn.LayerNorm)):
            norm.weight.uniform_(0.5, 1.5)
            norm.bias.uniform_(-0.3, 0.3)
    numpy_actor = NumpyActor.from_policy(policy)
    observation, goal = recorded_inputs(numpy_actor)
    expected = policy.act(observation, goal, explore=False)
    np.testing.assert_allclose(numpy_actor(observation, goal), expected, rtol=0, atol=2e-6)
    out = tmp_path / "policy.onnx"
    export_onnx(policy, out)
    onnx_actor = OnnxActor(out, info)
    np.testing.assert_allclose(onnx_actor(observation, goal), expected, rtol=0, atol=2e-6)
    exported, error = export_checkpoint(run / "checkpoint.pt", tmp_path / "checkpoint_policy.onnx")
    assert error <= 1e-5 and exported.info.hidden_size == 64
