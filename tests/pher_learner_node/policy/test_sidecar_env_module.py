"""The policy file's sidecar records the env's module (``train.env_module``) and ``network.layer_norm``:
evaluate.py runs a policy of a module-registered env without ``--env-module`` and refuses a conflicting one;
sidecars written before these keys load with the values such runs had."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from pher_learner_node.policy.export import export_checkpoint
from pher_learner_node.policy.file import load_policy_file, sha256_of, sidecar_path
from pher_learner_node.training.train_local import main as train_local_main

REPOSITORY = Path(__file__).resolve().parents[3]
EVALUATE = str(REPOSITORY / "scripts" / "evaluate.py")
MODULE = "tests.pher_sim_node.goal_envs"
ENV_ID = "PherTestPointReach-v0"


@pytest.fixture(scope="module")
def module_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One short epoch of the pure-numpy PherTestPointReach-v0 (a module-registered env), layer_norm on (~5 s)."""
    out = tmp_path_factory.mktemp("module_run")
    assert train_local_main(["--env", ENV_ID, "--env-module", MODULE, "--network.layer_norm", "true",
                             "--network.hidden_size", "32", "--epochs", "1", "--cycles", "2", "--num-envs", "2",
                             "--episodes-per-cycle", "2", "--updates-per-cycle", "5", "--test-episodes", "2",
                             "--torch-threads", "1", "--no-progress", "--no-plot", "--out", str(out)]) == 0  # fmt: skip
    return out / "checkpoint.pt"


@pytest.fixture(scope="module")
def module_onnx(module_checkpoint: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("module_export") / "point.onnx"
    export_checkpoint(module_checkpoint, out)
    return out


def evaluate(*args: str, cwd: Path, timeout: float = 180) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, EVALUATE, *args, "--no-progress"], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd)  # fmt: skip


def test_the_sidecar_and_the_checkpoint_record_the_env_module_and_layer_norm(
    module_checkpoint: Path, module_onnx: Path
) -> None:
    document = json.loads(sidecar_path(module_onnx).read_text())
    assert document["env_id"] == ENV_ID and document["env_module"] == MODULE and document["layer_norm"] is True
    for path in (module_onnx, module_checkpoint):
        info = load_policy_file(path).info
        assert (info.env_id, info.env_module, info.layer_norm) == (ENV_ID, MODULE, True)
        assert info.env_ref == f"{MODULE}:{ENV_ID}"


def test_a_sidecar_without_env_module_and_layer_norm_loads_with_their_old_values(
    module_onnx: Path, tmp_path: Path
) -> None:
    """A sidecar of before these keys: env_module "" (no module) and layer_norm False; the ONNX file still runs."""
    old = tmp_path / "old.onnx"
    old.write_bytes(module_onnx.read_bytes())
    document = json.loads(sidecar_path(module_onnx).read_text())
    del document["env_module"], document["layer_norm"]
    sidecar_path(old).write_text(json.dumps(document))
    loaded = load_policy_file(old)
    assert (loaded.info.env_module, loaded.info.layer_norm, loaded.info.env_ref) == ("", False, ENV_ID)
    assert loaded.sha256 == sha256_of(module_onnx)


def test_a_wrong_type_of_env_module_or_layer_norm_is_refused_in_one_line(module_onnx: Path, tmp_path: Path) -> None:
    from pher_learner_node.policy.file import PolicyFileError

    for key, value, message in (("env_module", 3, "env_module must be a str"),
                                ("layer_norm", "yes", "layer_norm must be a bool")):  # fmt: skip
        bad = tmp_path / f"bad_{key}.onnx"
        bad.write_bytes(module_onnx.read_bytes())
        document = json.loads(sidecar_path(module_onnx).read_text())
        document[key] = value
        sidecar_path(bad).write_text(json.dumps(document))
        with pytest.raises(PolicyFileError, match=message):
            load_policy_file(bad)


def test_evaluate_refuses_a_module_that_conflicts_with_the_recorded_one(module_onnx: Path, tmp_path: Path) -> None:
    for args, message in (
        (["--env-module", "examples.planar_reach"],
         f"--env-module examples.planar_reach: the policy's env {ENV_ID} was trained with env module {MODULE}$"),
        (["--env", f"examples.planar_reach:{ENV_ID}"], "--env-module examples.planar_reach: the policy's env"),
        (["--env", f"{MODULE}:{ENV_ID}", "--env-module", "examples.planar_reach"], "names module"),
    ):  # fmt: skip
        result = evaluate(str(module_onnx), *args, "--out", str(tmp_path / "never"), cwd=tmp_path)
        assert result.returncode == 2, result.stderr[-2000:]
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("evaluate.py: error: "), result.stderr[-2000:]
        assert re.search(message, lines[0]), lines[0]
    assert not (tmp_path / "never").exists()


@pytest.mark.dds
@pytest.mark.timeout(300)
def test_evaluate_runs_a_module_env_policy_without_env_module(
    module_onnx: Path, module_checkpoint: Path, tmp_path: Path
) -> None:
    """The sims evaluate.py starts import the recorded module: 5 episodes of the ONNX file and of the checkpoint."""
    for policy, kind in ((module_onnx, "onnx"), (module_checkpoint, "checkpoint")):
        out = tmp_path / f"eval_{kind}"
        result = evaluate(str(policy), "--episodes", "5", "--seed", "1", "--out", str(out), cwd=tmp_path)
        assert result.returncode == 0, result.stderr[-3000:]
        document = json.loads((out / "eval.json").read_text())
        assert document["episodes"] == 5 and document["policy_kind"] == kind
        assert (document["env_id"], document["env_module"]) == (ENV_ID, MODULE)
        assert all(1 <= e["length"] <= 15 for e in document["per_episode"]), document["per_episode"]
        assert f"on {MODULE}:{ENV_ID}" in result.stderr
    # the same module named explicitly is accepted (no conflict)
    again = evaluate(str(module_onnx), "--env-module", MODULE, "--episodes", "1", "--out", str(tmp_path / "same"),
                     cwd=tmp_path)  # fmt: skip
    assert again.returncode == 0, again.stderr[-3000:]
