"""Up-front checks of user input: the helpers, and train_local / compare / config_search exiting 2 with one line
before they build or start anything (run_stack, evaluate and pher-export have their own tests)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from pher_learner_node.front_door import (
    FrontDoorError,
    check_env_id,
    check_input_file,
    check_new_or_empty_dir,
    check_no_earlier_run,
    check_output_dir,
    check_output_file,
)

REPOSITORY = Path(__file__).resolve().parents[2]


def test_env_ids_are_checked_against_the_served_ones() -> None:
    assert check_env_id("FetchReach-v4") == "FetchReach-v4"
    with pytest.raises(FrontDoorError, match=r"--env: env_id 'FetchPush-v9' .* supported ids: .*FetchPush-v4"):
        check_env_id("FetchPush-v9")


def test_paths(tmp_path: Path) -> None:
    a_file = tmp_path / "file"
    a_file.write_text("x")
    assert check_output_dir(tmp_path / "new" / "run").is_dir()
    with pytest.raises(FrontDoorError, match="exists and is not a folder"):
        check_output_dir(a_file)
    with pytest.raises(FrontDoorError, match="cannot create or write there"):
        check_output_dir(Path("/proc/x"))
    with pytest.raises(FrontDoorError, match="cannot create or write there"):
        check_output_dir(a_file / "below")
    with pytest.raises(FrontDoorError, match="is a folder"):
        check_output_file(tmp_path)
    assert check_input_file(a_file, "POLICY") == a_file
    with pytest.raises(FrontDoorError, match=r"POLICY .*absent: no such file"):
        check_input_file(tmp_path / "absent", "POLICY")
    with pytest.raises(FrontDoorError, match="is not a file"):
        check_input_file(tmp_path, "POLICY")
    with pytest.raises(FrontDoorError, match="must be a new or empty folder"):
        check_new_or_empty_dir(tmp_path, "--record")
    assert not check_new_or_empty_dir(tmp_path / "bag", "--record").exists()  # checked, not created
    # a new folder under missing parents: its parents are not created, and an error names the folder itself
    assert not check_new_or_empty_dir(tmp_path / "a" / "b" / "bag", "--record").exists()
    assert not (tmp_path / "a").exists()
    with pytest.raises(FrontDoorError, match=r"^--record /proc/x/bag: cannot create or write there"):
        check_new_or_empty_dir(Path("/proc/x/bag"), "--record")
    with pytest.raises(FrontDoorError, match=rf"^--record {a_file}/bag: cannot create or write there"):
        check_new_or_empty_dir(a_file / "bag", "--record")


REFUSALS = [
    (["-m", "pher_learner_node.training.train_local", "--env", "FetchPush-v9", "--out", "{tmp}/run"],
     r"^train_local: error: --env: env_id 'FetchPush-v9' is not a supported goal environment"),
    (["-m", "pher_learner_node.training.train_local", "--env", "FetchReach-v4", "--out", "/proc/x"],
     r"^train_local: error: --out /proc/x: cannot create or write there"),
    (["-m", "pher_learner_node.training.train_local", "--out", "{tmp}/run", "--resume"],
     r"^train_local: error: --resume .*checkpoint.pt: no such file"),
    (["-m", "pher_learner_node.training.train_local", "--out", "{tmp}/run", "--from-bag", "{tmp}/nobag"],
     r"^train_local: error: --from-bag .*nobag: no such folder"),
    (["scripts/compare.py", "--env", "FetchPush-v9", "--epochs", "1", "--grid-dir", "{tmp}/grid"],
     r"^compare.py: error: --env: env_id 'FetchPush-v9'"),
    (["scripts/compare.py", "--env", "FetchReach-v4", "--epochs", "1", "--grid-dir", "/proc/grid"],
     r"^compare.py: error: --grid-dir /proc/grid: cannot create"),
    (["scripts/config_search.py", "--env", "Nope-v1", "--search-dir", "{tmp}/search"],
     r"^config_search.py: error: --env: env_id 'Nope-v1'"),
]  # fmt: skip
"""``(python arguments, the one stderr line)``: each command is refused before it builds or writes anything."""

_FORKING_RUNNER = r"""
import json, os, runpy, sys, traceback
import pher_learner_node.training.train_local  # its imports (torch, MuJoCo, ...) once, for every command
del sys.modules["pher_learner_node.training.train_local"]  # each command runs it afresh as __main__, as -m does


def run(argv):
    try:
        if argv[0] == "-m":
            sys.argv = argv[1:]
            runpy.run_module(argv[1], run_name="__main__", alter_sys=True)
        else:
            sys.argv = argv
            sys.path.insert(0, os.path.dirname(os.path.abspath(argv[0])))  # as `python scripts/x.py` puts it
            runpy.run_path(argv[0], run_name="__main__")
    except SystemExit as done:
        if done.code is None or isinstance(done.code, int):
            return done.code or 0
        print(done.code, file=sys.stderr)
    except BaseException:
        traceback.print_exc()
    else:
        return 0
    return 1


codes = []
for argv, stdout_path, stderr_path in json.loads(sys.argv[1]):
    pid = os.fork()
    if pid == 0:  # the command in a process of its own, its stdout and stderr in files
        for descriptor, path in ((1, stdout_path), (2, stderr_path)):
            os.dup2(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC), descriptor)
        code = run(argv)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    codes.append(os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]))
print(json.dumps(codes))
"""
"""Runs each ``python ARGV`` of ``sys.argv[1]`` (JSON: ``[[argv, stdout file, stderr file], ...]``) in a fork of ONE
interpreter that has imported train_local's dependencies (torch is imported once, not once per command), as the
interpreter would (``-m MODULE`` as ``__main__``, a script through runpy with its folder first on ``sys.path``);
prints the exit codes as a JSON list."""


def test_entry_points_refuse_bad_input_with_one_line_and_exit_2(tmp_path: Path) -> None:
    folders = [tmp_path / f"case{index}" for index in range(len(REFUSALS))]
    jobs = []
    for folder, (command, _) in zip(folders, REFUSALS, strict=True):
        folder.mkdir()
        jobs.append(
            [[part.replace("{tmp}", str(folder)) for part in command], str(folder / "out"), str(folder / "err")]
        )
    done = subprocess.run([sys.executable, "-c", _FORKING_RUNNER, json.dumps(jobs)], capture_output=True, text=True,
                          timeout=300, cwd=REPOSITORY)  # fmt: skip
    assert done.returncode == 0 and not done.stderr, f"the runner failed:\n{done.stderr[-3000:]}"
    problems = []
    for folder, (_, message), (args, _, _), code in zip(folders, REFUSALS, jobs, json.loads(done.stdout), strict=True):
        stderr = (folder / "err").read_text()
        lines = stderr.strip().splitlines()
        if code != 2 or not (len(lines) == 1 and re.search(message, lines[0])):
            problems.append(f"{args}: exit {code}, want 2 and one stderr line matching {message!r}:\n{stderr[-2000:]}")
        if any((folder / name).exists() for name in ("run", "grid", "search")):  # nothing was created
            problems.append(f"{args}: created {sorted(p.name for p in folder.iterdir())}")
    assert not problems, "\n".join(problems)


def test_an_earlier_runs_checkpoint_is_refused_and_a_folder_without_one_is_not(tmp_path: Path) -> None:
    assert check_no_earlier_run(tmp_path / "new") == tmp_path / "new"
    (tmp_path / "progress.csv").write_text("epoch\n")  # a CSV alone is no run to continue
    assert check_no_earlier_run(tmp_path) == tmp_path
    (tmp_path / "checkpoint.pt").write_bytes(b"")
    with pytest.raises(FrontDoorError, match=r"^--out .* holds the checkpoint of an earlier run: --resume continues"):
        check_no_earlier_run(tmp_path)
