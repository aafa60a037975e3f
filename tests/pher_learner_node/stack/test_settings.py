"""run_stack's config resolution and argv building, without ROS processes."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from pher_learner_node.config import ReplayMode
from pher_learner_node.stack.cli import Stack, build_parser, prepare, ros_value, sim_base_name
from pher_learner_node.stack.settings import CONFIG_DIR, SettingsError, StackSettings, read_params_file, resolve


def write(path: Path, document: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(document))


def test_precedence_defaults_files_env_overlay_cli(tmp_path: Path) -> None:
    write(tmp_path / "stack.yaml", {
        "/**": {"ros__parameters": {"train": {"env_id": "FetchPush-v4", "epochs": 7}, "ddpg": {"batch_size": 512}}},
        "run_stack": {"ros__parameters": {"num_sims": 3, "sim": {"step_timeout_s": 2.0}}},
        "pher_learner": {"ros__parameters": {"checkpoint_period_s": 5.0}},
    })  # fmt: skip
    write(tmp_path / "policy.yaml", {"pher_policy": {"ros__parameters": {"max_backlog_episodes": 4}}})
    write(
        tmp_path / "env" / "FetchReach-v4.yaml",
        {"/**": {"ros__parameters": {"ddpg": {"batch_size": 64}, "train": {"epochs": 3}}}},
    )
    pushed = resolve(None, {}, {}, tmp_path)
    assert pushed.learner_config.train.env_id == "FetchPush-v4" and pushed.learner_config.ddpg.batch_size == 512
    assert pushed.num_sims == 3 and pushed.sim_params == {"step_timeout_s": 2.0}
    assert pushed.policy_params == {"max_backlog_episodes": 4} and pushed.learner_params == {"checkpoint_period_s": 5.0}
    reach = resolve("FetchReach-v4", {"train.epochs": 9}, {"num_sims": 1}, tmp_path)
    assert reach.learner_config.ddpg.batch_size == 64  # the overlay beats stack.yaml
    assert reach.learner_config.train.epochs == 9  # the CLI beats the overlay
    assert reach.learner_config.replay.mode is ReplayMode.PHER and reach.num_sims == 1


def test_the_shipped_config_files_resolve() -> None:
    push = resolve(None, {}, {}, CONFIG_DIR)
    assert push.learner_config.train.env_id == "FetchPush-v4" and push.learner_config.replay.mode is ReplayMode.PHER
    assert push.sim_params == {"tools_rate_hz": 20.0}  # the stack's sims rate-limit joint_states and clock
    reach = resolve("FetchReach-v4", {}, {}, CONFIG_DIR)
    assert reach.learner_config.train.epochs == 5 and reach.learner_config.network.hidden_size == 64
    document = reach.params_document()
    assert document["/**"]["ros__parameters"]["train.env_id"] == "FetchReach-v4"


@pytest.mark.parametrize(
    ("document", "message"),
    [({"/**": {"params": {}}}, "ros__parameters"), ({"someone": {"ros__parameters": {}}}, "unknown node"),
     ({"/**": {"ros__parameters": {"replay": {"mode": "best"}}}}, "replay.mode"),
     ({"/**": {"ros__parameters": {"ddpg": {"batch_size": 0}}}}, "batch_size")],
)  # fmt: skip
def test_bad_files_name_the_problem(tmp_path: Path, document: dict, message: str) -> None:
    write(tmp_path / "stack.yaml", document)
    with pytest.raises(SettingsError, match=message):
        resolve(None, {}, {}, tmp_path)


def test_settings_round_trip_through_the_run_folder(tmp_path: Path) -> None:
    settings = resolve("FetchReach-v4", {"replay.alpha": 0.5}, {}, CONFIG_DIR)
    params = settings.write(tmp_path)
    assert read_params_file(params)["/**"]["replay.alpha"] == 0.5
    import json

    again = StackSettings.from_json(json.loads((tmp_path / "run_config.json").read_text()))
    assert again.learner_config == settings.learner_config and again.stack_params == settings.stack_params


def test_resume_needs_a_run_folder(tmp_path: Path) -> None:
    with pytest.raises(SettingsError, match="--out"):
        prepare(build_parser().parse_args(["--resume"]))
    with pytest.raises(SettingsError, match="checkpoint"):
        prepare(build_parser().parse_args(["--resume", "--out", str(tmp_path)]))


def test_argv_of_the_children(tmp_path: Path) -> None:
    settings = resolve("FetchReach-v4", {"train.seed": 2}, {"num_sims": 2}, CONFIG_DIR)
    stack = Stack(settings, tmp_path, resume=False, record=None)
    assert stack.sim_ids == ["fetch_reach_0", "fetch_reach_1"] and stack.eval_sim_ids == ["fetch_reach_eval"]
    specs = {spec.name: spec for spec in stack.specs()}
    first = specs["fetch_reach_1"].argv(0)
    assert "seed:=2001" in first and "first_episode:=0" in first and "sim_id:=fetch_reach_1" in first
    respawned = specs["fetch_reach_1"].argv(2)
    assert "seed:=2201" in respawned and "first_episode:=2000000" in respawned
    learner = specs["learner"].argv(0)
    assert "sim_ids:=[fetch_reach_0, fetch_reach_1]" in learner and "resume:=false" in learner
    assert "resume:=false" in specs["learner"].argv(1)  # respawned before any checkpoint: a fresh start
    (tmp_path / "checkpoint.pt").write_bytes(b"")
    assert "resume:=true" in specs["learner"].argv(1)  # respawned: continue from the checkpoint
    assert sim_base_name("HandManipulateBlockRotateZ-v1") == "hand_manipulate_block_rotate_z"
    assert ros_value(True) == "true" and ros_value(["a", "b"]) == "[a, b]"
