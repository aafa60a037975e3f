"""Multi-host naming and run_stack's role/discovery/key options (no DDS)."""

from __future__ import annotations

from pathlib import Path

import pytest

from pher_learner_node.stack import roles
from pher_learner_node.stack.cli import Stack, build_parser, distribution, main, prepare
from pher_learner_node.stack.roles import StackRole
from pher_learner_node.stack.settings import SettingsError
from pher_learner_node.stack.supervisor import ChildRole
from pher_msgs_py.ros_env import DiscoveryMode, discovery_environment
from pher_msgs_py.ros_messages import host_counts_to_msg
from pher_msgs_py.stats import host_counts_from_msg

KEY = "0123456789abcdef0123"


@pytest.mark.parametrize(
    ("hostname", "label"),
    [("Lab-PC.02.local", "lab_pc"), ("42box", "h42box"), ("a__b--c", "a_b_c"), ("x" * 40, "x" * 20), ("---", "h")],
)
def test_host_labels_are_ros_name_tokens(hostname: str, label: str) -> None:
    assert roles.host_label(hostname) == label
    assert roles.check_host_label(label) == label


def test_sim_ids_carry_run_and_host_and_parse_back() -> None:
    sim = roles.training_sim_id("r1", "lab2", "FetchReach-v4", 3)
    evaluation = roles.eval_sim_id("r1", "lab1", "FetchReach-v4")
    assert (sim, evaluation) == ("r1_lab2_fetch_reach_3", "r1_lab1_fetch_reach_eval")
    assert roles.sim_host(sim, "r1", "FetchReach-v4", "local") == "lab2"
    assert roles.sim_host("r1_my_host_2_fetch_reach_0", "r1", "FetchReach-v4", "local") == "my_host_2"
    assert roles.sim_host("fetch_reach_0", "", "FetchReach-v4", "here") == "here"
    assert roles.sim_host("r2_lab2_fetch_reach_0", "r1", "FetchReach-v4", "here") == "here"
    assert roles.run_prefix("r1") == "r1_" and roles.run_prefix("") == ""


@pytest.mark.parametrize("bad", ["", "1run", "Run", "a__b", "a_", "a" * 17, "a-b"])
def test_bad_run_ids_are_refused(bad: str) -> None:
    with pytest.raises(ValueError, match="--run-id"):
        roles.check_run_id(bad)


def test_too_long_sim_ids_are_refused_with_the_options_to_shorten() -> None:
    with pytest.raises(ValueError, match="shorter --run-id/--host-label"):
        roles.training_sim_id("a" * 16, "b" * 20, "HandManipulateBlockRotateZ-v1", 0)


def test_host_counts_round_trip_as_labelled_integers() -> None:
    counts = {"lab1": 3, "lab2": 120}
    assert host_counts_from_msg(host_counts_to_msg(counts)) == counts
    assert host_counts_from_msg(host_counts_to_msg({})) == {}


def test_discovery_environments() -> None:
    assert discovery_environment(DiscoveryMode.LOCALHOST) == {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    assert discovery_environment(DiscoveryMode.STATIC, "10.0.0.2,10.0.0.3") == {
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_STATIC_PEERS": "10.0.0.2;10.0.0.3",
    }
    server = discovery_environment(DiscoveryMode.SERVER, server="10.0.0.1:11811")
    assert server["ROS_DISCOVERY_SERVER"] == "10.0.0.1:11811" and server["ROS_SUPER_CLIENT"] == "TRUE"
    with pytest.raises(ValueError, match="--peers"):
        discovery_environment(DiscoveryMode.STATIC)
    with pytest.raises(ValueError, match="--discovery-server"):
        discovery_environment(DiscoveryMode.SERVER)


def test_subnet_without_a_key_is_a_config_error(monkeypatch: pytest.MonkeyPatch, capsys, tmp_path: Path) -> None:
    monkeypatch.delenv("PHER_STACK_KEY", raising=False)
    monkeypatch.delenv("PHER_STACK_KEY_FILE", raising=False)
    assert main(["--discovery", "subnet", "--out", str(tmp_path / "run")]) == 2
    assert "give a key" in capsys.readouterr().err
    key_file = tmp_path / "key"
    key_file.write_text(KEY)
    key_file.chmod(0o644)
    assert main(["--discovery", "subnet", "--key-file", str(key_file), "--out", str(tmp_path / "run")]) == 2
    assert "chmod 600" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()  # refused before anything was written or started


def test_roles_need_a_run_id_and_plain_runs_refuse_one(capsys) -> None:
    assert main(["--role", "sims"]) == 2
    assert "--run-id" in capsys.readouterr().err
    assert main(["--run-id", "r1"]) == 2
    assert "go with --role" in capsys.readouterr().err


def test_a_key_file_wins_over_an_inherited_key(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("PHER_STACK_KEY", "some-other-inherited-key")
    key_file = tmp_path / "key"
    key_file.write_text(KEY)
    key_file.chmod(0o600)
    args = build_parser().parse_args(
        ["--discovery", "subnet", "--key-file", str(key_file), "--role", "sims", "--run-id", "r1", "--host-label", "b"]
    )
    role, run_id, host, variables = distribution(args)
    assert (role, run_id, host) == (StackRole.SIMS, "r1", "b")
    assert variables["PHER_STACK_KEY"] == "" and variables["PHER_STACK_KEY_FILE"] == str(key_file.resolve())


def children(arguments: list[str], tmp_path: Path) -> Stack:
    args = build_parser().parse_args([*arguments, "--env", "FetchReach-v4", "--out", str(tmp_path)])
    role, run_id, host, _ = distribution(args)
    settings, run_dir = prepare(args)
    return Stack(settings, run_dir, False, None, role, run_id, host)


def test_a_sims_host_starts_only_prefixed_training_sims(tmp_path: Path) -> None:
    stack = children(["--role", "sims", "--run-id", "r1", "--host-label", "lab2", "--num-sims", "2"], tmp_path)
    specs = stack.specs()
    assert [s.name for s in specs] == ["r1_lab2_fetch_reach_0", "r1_lab2_fetch_reach_1"]
    assert {s.role for s in specs} == {ChildRole.SIM}
    argv = specs[0].argv(0)
    assert "sim_id:=r1_lab2_fetch_reach_0" in argv and "__node:=sim_r1_lab2_fetch_reach_0" in argv


def test_a_learner_host_discovers_its_run_and_may_have_no_sims(tmp_path: Path) -> None:
    stack = children(["--role", "learner", "--run-id", "r1", "--host-label", "lab1", "--num-sims", "0"], tmp_path)
    specs = {s.name: s for s in stack.specs()}
    assert set(specs) == {"learner", "policy", "r1_lab1_fetch_reach_eval"}
    learner = specs["learner"].argv(0)
    assert "run_id:=r1" in learner and "host_label:=lab1" in learner
    assert not any(a.startswith("sim_ids:=") for a in learner)  # discovery of /pher/r1_*/spec
    assert "eval_sim_ids:=[r1_lab1_fetch_reach_eval]" in learner
    assert "run_id:=r1" in specs["policy"].argv(0)


def _params(argv: list[str]) -> dict[str, str]:
    return dict(item.split(":=", 1) for item in argv if ":=" in item and not item.startswith("__node"))


@pytest.mark.parametrize("role_args", [[], ["--role", "sims", "--run-id", "r1", "--host-label", "lab2"]])
def test_packed_sims_get_the_seeds_and_episode_ids_their_own_processes_would(
    tmp_path: Path, role_args: list[str]
) -> None:
    """--envs-per-process 2 with 3 sims: a batch process of [0, 1] and sim 2's own process (a sim left over
    runs as with 1), seeds and respawn offsets as if unpacked."""
    one = {s.name: s for s in children([*role_args, "--num-sims", "3"], tmp_path / "one").specs()}
    packed = {s.name: s for s in children([*role_args, "--num-sims", "3", "--envs-per-process", "2"],
                                          tmp_path / "two").specs()}  # fmt: skip
    singles = [name for name, s in one.items() if s.role is ChildRole.SIM]
    processes = [name for name, s in packed.items() if s.role is ChildRole.SIM]
    base = singles[0].rsplit("_", 1)[0]
    assert processes == [f"{base}_b0", singles[2]]
    for respawns in (0, 2):
        first = _params(packed[processes[0]].argv(respawns))
        assert first["batch_sim_ids"] == f"[{singles[0]}, {singles[1]}]" and first["sim_id"] == processes[0]
        alone = _params(one[singles[0]].argv(respawns))
        assert (first["seed"], first["first_episode"]) == (alone["seed"], alone["first_episode"])
        assert packed[singles[2]].argv(respawns) == one[singles[2]].argv(respawns)
    assert not any("batch_sim_ids" in a for s in one.values() for a in s.argv(0))  # 1: a process per sim


def test_envs_per_process_must_be_positive(tmp_path: Path) -> None:
    with pytest.raises(SettingsError, match="envs_per_process must be >= 1"):
        children(["--envs-per-process", "0"], tmp_path)


def test_a_new_run_refuses_a_run_folder_with_a_checkpoint(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """``run_stack --out DIR`` without ``--resume`` on the folder of an earlier run exits 2 with one line and
    leaves the folder as it was (a new run would overwrite its checkpoint, CSV and config at the first epoch)."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "checkpoint.pt").write_bytes(b"an earlier run's checkpoint")
    (run / "progress.csv").write_text("epoch\n1\n")
    before = {path.name: path.read_bytes() for path in run.iterdir()}
    assert main(["--env", "FetchReach-v4", "--out", str(run), "--no-progress"]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert error == [f"run_stack: --out {run} holds the checkpoint of an earlier run: --resume continues it, "
                     "or choose another --out"], error  # fmt: skip
    assert {path.name: path.read_bytes() for path in run.iterdir()} == before
