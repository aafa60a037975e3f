"""The env factory accepts any registered goal env and refuses a bad one in one line per rule (DDS-free)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pher_learner_node.config import DDPGConfig, TargetClip
from pher_learner_node.training.rollout import LockstepEnvs, task_info
from pher_msgs_py import EnvSpec
from pher_sim_node import env_catalog, envs
from pher_sim_node.config import SimConfig
from pher_sim_node.core import SimCore
from tests.pher_sim_node import goal_envs

MODULE = "tests.pher_sim_node.goal_envs"
REPOSITORY = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("flaw", sorted(goal_envs.FLAWS))
def test_each_bad_env_is_refused_naming_its_flaw(flaw: str) -> None:
    with pytest.raises(envs.UnsupportedEnvError) as caught:
        envs.check_env_id(goal_envs.bad_id(flaw), MODULE)
    line = str(caught.value)
    assert goal_envs.FLAWS[flaw] in line and "\n" not in line


@pytest.mark.parametrize(
    ("env_id", "module", "message"),
    [
        ("PherTestBadNoComputeReward-v0", MODULE, "env has no compute_reward(achieved_goal, desired_goal, info)"),
        ("PherTestBadNoMaxSteps-v0", MODULE, "env has no max_episode_steps"),
        ("PherTestPointReach-v0", "no_such_module_here", "env module 'no_such_module_here' cannot be imported: "
                                                         "ModuleNotFoundError"),
        ("PherTestNoSuchId-v0", MODULE, "'PherTestNoSuchId-v0' is not a supported goal environment; supported ids: "),
        (f"{MODULE}:PherTestPointReach-v0", "other.module", "names module 'tests.pher_sim_node.goal_envs', "
                                                            "env_module names 'other.module'"),
    ],
)  # fmt: skip
def test_other_rules_name_what_is_missing(env_id: str, module: str, message: str) -> None:
    with pytest.raises(envs.UnsupportedEnvError, match=message.replace("(", r"\(").replace(")", r"\)")):
        envs.check_env_id(env_id, module)


def test_module_id_form_and_env_module_name_the_same_env() -> None:
    assert envs.check_env_id(f"{MODULE}:PherTestPointReach-v0") == envs.EnvRef("PherTestPointReach-v0", MODULE)
    assert envs.check_env_id("PherTestPointReach-v0", MODULE) == envs.EnvRef("PherTestPointReach-v0", MODULE)
    assert str(envs.EnvRef("PherTestPointReach-v0", MODULE)) == f"{MODULE}:PherTestPointReach-v0"


def test_an_env_without_mujoco_takes_its_action_names_and_has_no_joint_states() -> None:
    core = SimCore(SimConfig(f"{MODULE}:PherTestPointReach-v0", seed=1))
    spec = core.spec
    assert (spec.env_id, spec.env_module, spec.max_episode_steps) == ("PherTestPointReach-v0", MODULE, goal_envs.STEPS)
    assert spec.action_names == ("vx", "vy") and spec.joint_names == () and spec.joint_states is False
    assert EnvSpec.from_json(spec.to_json()) == spec
    assert '"joint_states": false' in spec.to_json() and f'"env_module": "{MODULE}"' in spec.to_json()
    assert core.joint_state()[1].size == 0
    assert core.goal_pose()[0].shape == (3,)  # a 2-D goal padded with z = 0
    core.close()


def test_a_mujoco_env_outside_the_catalog_gets_generic_names_and_every_joint() -> None:
    core = SimCore(SimConfig("PherTestFetchReach-v0", env_module=MODULE))
    assert core.spec.action_names == ("a0", "a1", "a2", "a3") and core.spec.joint_states is True
    assert "robot0:shoulder_pan_joint" in core.spec.joint_names
    assert '"joint_states"' not in core.spec.to_json()  # only written when false
    core.close()


def test_the_paper_envs_spec_json_has_no_new_keys() -> None:
    core = SimCore(SimConfig("FetchReach-v4"))
    text = core.spec.to_json()
    assert "env_module" not in text and "joint_states" not in text
    core.close()


def test_success_is_read_from_is_success_or_success() -> None:
    assert envs.success_of({"is_success": 1.0}) == 1.0
    assert envs.success_of({"success": True}) == 1.0
    assert envs.success_of({"success": False, "is_success": 1.0}) == 1.0
    assert envs.success_of({}) == 0.0


def test_point_maze_is_served_with_its_success_key_and_reward_bounds() -> None:
    core = SimCore(SimConfig("PointMaze_UMaze-v3", seed=0))
    assert core.spec.max_episode_steps == 300 and core.spec.goal_size == 2
    core.close()
    env = envs.make_env("PointMaze_UMaze-v3")
    assert task_info(env).reward_bounds == (0.0, 1.0)
    env.close()


@pytest.mark.parametrize(("env_id", "bounds"), [("FetchReach-v4", (-1.0, 0.0)), ("FetchPushDense-v4", (-1.0, 0.0)),
                                                ("FetchReachDense-v4", (-1.0, 0.0)), ("PointMaze_UMazeDense-v3", None),
                                                ("PherTestFetchReach-v0", (-1.0, 0.0))])  # fmt: skip
def test_reward_bounds(env_id: str, bounds: tuple[float, float] | None) -> None:
    env = envs.make_env(env_id, module=MODULE)
    assert task_info(env).reward_bounds == bounds
    env.close()


def test_target_clip_is_todays_for_fetch_and_follows_the_reward_range() -> None:
    """The Fetch clip is ``[-1/(1-γ), 0]`` exactly; rewards in [0, 1] clip to ``[0, 1/(1-γ)]``; unknown: none."""
    config = DDPGConfig(gamma=0.98)
    assert config.target_bounds((-1.0, 0.0)) == config.target_range == (-1.0 / (1.0 - 0.98), 0.0)
    assert config.target_bounds((0.0, 1.0)) == (0.0, 1.0 / (1.0 - 0.98))
    assert config.target_bounds(None) is None
    assert DDPGConfig(target_clip=TargetClip.MINUS_ONE_ZERO).target_bounds(None) == config.target_range
    assert DDPGConfig(clip_target=False).target_bounds((-1.0, 0.0)) is None


def test_declared_reward_bounds_win_over_the_probe() -> None:
    class Declared:
        reward_bounds = (-2.0, 3.0)

    assert env_catalog.reward_bounds("PherTestX-v0", Declared(), 2) == (-2.0, 3.0)
    with pytest.raises(ValueError, match="reward_bounds must have low <= high"):
        Declared.reward_bounds = (1.0, 0.0)
        env_catalog.reward_bounds("PherTestX-v0", Declared(), 2)


def test_lockstep_envs_of_a_module_env_run_in_env_worker_processes() -> None:
    """The env worker process imports the module itself (the ``MODULE:ID`` reference travels to it)."""
    envs_ = LockstepEnvs(f"{MODULE}:PherTestPointReach-v0", [1, 2, 3], processes=2)
    try:
        episodes, success = envs_.run(lambda o, g: np.clip((g - o) * 5.0, -1.0, 1.0))
        assert len(episodes) == 3 and success.mean() == 1.0
        assert "mujoco" not in envs_.state()["envs"][0]
    finally:
        envs_.close()


def test_run_stack_refuses_a_bad_env_with_exit_2_before_anything_starts(tmp_path: Path) -> None:
    out = tmp_path / "run"
    result = subprocess.run(
        [sys.executable, "scripts/run_stack.py", "--env", goal_envs.bad_id("scalar_reward"), "--env-module", MODULE,
         "--epochs", "1", "--out", str(out)],
        cwd=REPOSITORY, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode == 2, result.stderr
    assert result.stderr.strip().splitlines() == [
        f"run_stack: --env: env_id '{goal_envs.bad_id('scalar_reward')}' is not a goal environment: "
        f"{goal_envs.FLAWS['scalar_reward']}"
    ]
    assert not out.exists()
