"""The config search's bookkeeping (search.yaml, which runs are pending, reusing a grid run), its
summary table, and the job runner's stop rule on real child processes."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from pher_learner_node.experiments.aggregate import RunCurve
from pher_learner_node.experiments.grid import GridError, Job, run_jobs
from pher_learner_node.experiments.search import (
    SEARCH_FILE,
    Candidate,
    SearchSpec,
    best,
    candidate_config,
    check_or_write_search_file,
    format_search_table,
    pending_jobs,
    reached,
    reuse_run,
    summarize_candidate,
)
from pher_learner_node.run_folder import nested

HEADER = "epoch,env_steps,test_success,wall_s\n"


def write_progress(folder: Path, successes: list[float], seconds_per_epoch: float = 10.0) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    rows = "".join(f"{e},{e * 1000},{s},{e * seconds_per_epoch}\n" for e, s in enumerate(successes, start=1))
    (folder / "progress.csv").write_text(HEADER + rows)


def spec(*candidates: Candidate, seeds: tuple[int, ...] = (0,), target: float = 0.9) -> SearchSpec:
    return SearchSpec("FetchReach-v4", "pher", seeds, target, 4, candidates, ("--torch-threads", "1"))


def test_candidate_and_spec_validation() -> None:
    with pytest.raises(GridError, match="must match"):
        Candidate("Bad Name", ())
    with pytest.raises(GridError, match="may not set"):
        Candidate("seeded", ("--seed", "3"))
    with pytest.raises(GridError, match="target"):
        spec(Candidate("a", ()), target=0.0)
    with pytest.raises(GridError, match="distinct"):
        spec(Candidate("a", ()), Candidate("a", ("--batch-size", "8")))
    with pytest.raises(GridError, match="may not set"):
        SearchSpec("FetchReach-v4", "pher", (0,), 0.9, 4, (Candidate("a", ()),), ("--replay", "per"))


def test_reached_reads_the_first_epoch_at_the_target(tmp_path: Path) -> None:
    assert not reached(tmp_path / "missing", 0.5)
    write_progress(tmp_path / "a" / "seed0", [0.0, 0.4, 0.5])
    assert reached(tmp_path / "a" / "seed0", 0.5)
    assert not reached(tmp_path / "a" / "seed0", 0.6)


def test_pending_jobs_skip_reached_and_capped_runs_and_resume_the_rest(tmp_path: Path) -> None:
    done, capped, partial, new = (Candidate(n, ()) for n in ("done", "capped", "partial", "new"))
    search = spec(done, capped, partial, new)
    write_progress(tmp_path / "done" / "seed0", [0.2, 0.95])
    write_progress(tmp_path / "capped" / "seed0", [0.0, 0.1, 0.2, 0.3])
    write_progress(tmp_path / "partial" / "seed0", [0.0])
    (tmp_path / "partial" / "seed0" / "checkpoint.pt").write_bytes(b"x")
    lines: list[str] = []
    jobs = pending_jobs(search, tmp_path, lines.append)
    assert [job.label for job in jobs] == ["partial seed 0", "new seed 0"]
    assert "--resume" in jobs[0].command and "--resume" not in jobs[1].command
    assert jobs[1].command[-2:] == ("--torch-threads", "1") and "--epochs" in jobs[1].command
    assert any(line.startswith("[done]   done seed 0: reached") for line in lines)
    assert any(line.startswith("[done]   capped seed 0: 4 epochs without") for line in lines)


def test_search_file_binds_names_to_arguments_and_adds_new_candidates(tmp_path: Path) -> None:
    check_or_write_search_file(spec(Candidate("a", ("--batch-size", "8"))), tmp_path)
    check_or_write_search_file(spec(Candidate("b", ())), tmp_path)
    recorded = yaml.safe_load((tmp_path / SEARCH_FILE).read_text())
    assert recorded["candidates"] == {"a": ["--batch-size", "8"], "b": []}
    with pytest.raises(GridError, match="candidate 'a' was recorded"):
        check_or_write_search_file(spec(Candidate("a", ("--batch-size", "16"))), tmp_path)
    with pytest.raises(GridError, match="target"):
        check_or_write_search_file(spec(Candidate("b", ()), target=0.5), tmp_path)


def curve(name: str, seed: int, successes: list[float], seconds_per_epoch: float) -> RunCurve:
    epochs = np.arange(1, len(successes) + 1, dtype=np.float64)
    return RunCurve(name, seed, epochs, epochs * 1000, np.array(successes), epochs * seconds_per_epoch)


def test_summary_takes_each_seeds_first_crossing_over_its_whole_curve() -> None:
    """Seeds of different lengths (each stops at its own target) are not truncated to the shortest."""
    result = summarize_candidate("a", [curve("a", 0, [0.0, 0.9], 10.0), curve("a", 1, [0.1, 0.5, 0.2, 0.95], 20.0),
                                       curve("a", 2, [0.0, 0.1, 0.2], 30.0)], 0.9)  # fmt: skip
    assert result.env_steps == (2000.0, 4000.0, math.inf)
    assert result.wall_s == (20.0, 80.0, math.inf)
    assert result.reached == 2 and result.seeds == 3 and result.epochs_run == 4
    assert result.median_env_steps == 4000.0 and result.median_wall_s == 80.0
    assert result.seconds_per_epoch == 20.0


def test_best_and_table_rank_by_env_steps_and_by_wall_clock() -> None:
    fast_wall = summarize_candidate("cheap", [curve("cheap", 0, [0.0, 0.0, 0.9], 5.0)], 0.9)  # 3000 steps, 15 s
    few_steps = summarize_candidate("heavy", [curve("heavy", 0, [0.0, 0.9], 30.0)], 0.9)  # 2000 steps, 60 s
    never = summarize_candidate("never", [curve("never", 0, [0.0, 0.1], 1.0)], 0.9)
    by_steps, by_wall = best([fast_wall, few_steps, never])
    assert by_steps is few_steps and by_wall is fast_wall
    assert best([never]) == (None, None)
    table = format_search_table([never, fast_wall, few_steps], {"heavy": ["--batch-size", "4096"]}, 0.9)
    rows = table.splitlines()[2:]
    assert [row.split(" | ")[0] for row in rows] == ["| heavy", "| cheap", "| never"]
    assert rows[0] == "| heavy | `--batch-size 4096` | 1/1 | 2,000 | 2k | 1.0 | 1.0 | 30.0 |"
    assert rows[2] == "| never | `(defaults)` | 0/1 | never | never | never | never | 1.0 |"


def test_reuse_run_checks_the_config_and_cuts_the_csv_at_the_target(tmp_path: Path) -> None:
    candidate = Candidate("small", ("--batch-size", "64"))
    search = spec(candidate, target=0.5)
    source = tmp_path / "grid_run"
    write_progress(source, [0.0, 0.6, 0.2, 1.0])
    flat = candidate_config(search, candidate, 0)
    flat["train.epochs"] = 60  # a longer grid run of the same config is fine
    del flat["ddpg.clip_target"]  # so is a config.yaml written before a field existed (its default applies)
    (source / "config.yaml").write_text(yaml.safe_dump(nested(flat), sort_keys=False))
    search_dir = tmp_path / "search"
    destination = reuse_run(search, candidate, 0, source, search_dir)
    assert (destination / "progress.csv").read_text() == HEADER + "1,1000,0.0,10.0\n2,2000,0.6,20.0\n"
    with pytest.raises(GridError, match="already has a run"):
        reuse_run(search, candidate, 0, source, search_dir)
    with pytest.raises(GridError, match=r"ddpg\.batch_size: 64 != 128"):
        reuse_run(spec(Candidate("other", ("--batch-size", "128")), target=0.5), Candidate("other", ("--batch-size", "128")),
                  0, source, search_dir)  # fmt: skip
    with pytest.raises(GridError, match=r"train\.seed"):
        reuse_run(search, candidate, 1, source, search_dir)


def counting_job(folder: Path, label: str, exit_code: int | None = None) -> Job:
    """A real child process that appends one progress row every 0.1 s with success rising by 0.1
    (forever), or exits at once with ``exit_code``."""
    if exit_code is not None:
        script = f"import sys; sys.exit({exit_code})"
    else:
        script = (
            "import pathlib, time\n"
            f"path = pathlib.Path({str(folder / 'progress.csv')!r})\n"
            "rows = ['epoch,env_steps,test_success,wall_s']\n"
            "for epoch in range(1, 10**6):\n"
            "    rows.append(f'{epoch},{epoch * 10},{min(1.0, epoch / 10)},{epoch * 0.1}')\n"
            "    temporary = path.with_name('.tmp'); temporary.write_text('\\n'.join(rows) + '\\n'); temporary.replace(path)\n"
            "    time.sleep(0.1)\n"
        )  # fmt: skip
    return Job(label, folder, (sys.executable, "-c", script))


@pytest.mark.timeout(60)
def test_run_jobs_stops_a_run_at_its_rule_and_reports_real_failures(tmp_path: Path) -> None:
    lines: list[str] = []
    jobs = [counting_job(tmp_path / "a", "a"), counting_job(tmp_path / "b", "b", exit_code=3)]
    failed = run_jobs(jobs, parallel=2, report=lines.append, stop=lambda folder: reached(folder, 0.3), poll_s=0.05)
    assert [job.label for job in failed] == ["b"]
    rows = (tmp_path / "a" / "progress.csv").read_text().splitlines()
    assert 4 <= len(rows) - 1 < 40, "the forever-running child was not stopped soon after reaching 0.3"
    assert any(line.startswith("[stop]   a:") for line in lines)
    assert any(line.startswith("[FAILED] b: exit 3") for line in lines)
    assert "$ " in (tmp_path / "a" / "train.log").read_text()
