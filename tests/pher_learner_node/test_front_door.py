"""Up-front checks of user input: the helpers, and train_local / compare / config_search exiting 2 with one line
before they build or start anything (run_stack, evaluate and pher-export have their own tests)."""

from __future__ import annotations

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


@pytest.mark.parametrize(
    ("command", "message"),
    [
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
    ],
)  # fmt: skip
def test_entry_points_refuse_bad_input_with_one_line_and_exit_2(
    command: list[str], message: str, tmp_path: Path
) -> None:
    args = [part.replace("{tmp}", str(tmp_path)) for part in command]
    result = subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=180, cwd=REPOSITORY)
    assert result.returncode == 2, result.stderr[-2000:]
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and re.search(message, lines[0]), result.stderr[-2000:]
    assert not (tmp_path / "run").exists()  # nothing was created
    assert not (tmp_path / "grid").exists() and not (tmp_path / "search").exists()
