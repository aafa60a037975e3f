"""grid_progress: counts from real progress.csv files, the rate and time left by hand, the period, and
run_jobs reporting it between polls of real processes."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from pher_learner_node.experiments.grid import Job, run_jobs
from pher_learner_node.experiments.grid_progress import GridProgress, duration_text


def write_epochs(folder: Path, epochs: int) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    rows = "".join(f"{e},{e * 1000}\n" for e in range(1, epochs + 1))
    (folder / "progress.csv").write_text("epoch,env_steps\n" + rows)


def test_duration_text() -> None:
    assert [duration_text(s) for s in (0, 40.4, 59.9, 60, 719, 3600, 3900, 36_000, -5)] == [
        "0 s", "40 s", "60 s", "1 min", "11 min", "1 h 00 min", "1 h 05 min", "10 h 00 min", "0 s"
    ]  # fmt: skip


def test_the_line_counts_every_run_up_to_its_target_and_rates_this_invocation_only(tmp_path: Path) -> None:
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    write_epochs(a, 10)  # done before this command: counts as done, not in the rate
    write_epochs(b, 2)
    progress = GridProgress({a: ("uniform seed 0", 10), b: ("pher seed 0", 10), c: ("pher seed 1", 10)}, 60.0, 100.0)
    assert progress.start_epochs == 12
    assert progress.due(159.0) is None  # within the period
    line = progress.due(160.0, [b, c])
    assert line == ("[progress] 12/30 epochs (40.0 %); no epoch finished in the 1 min since this command "
                    "started; running: pher seed 0 2/10, pher seed 1 0/10")  # fmt: skip
    assert progress.due(200.0) is None  # the period counts from the last line
    write_epochs(b, 8)
    write_epochs(c, 12)  # past its target (a raised budget ran further): counted up to 10
    # 10 + 8 + 10 = 28 done, 16 of them in this invocation's 1,200 s: 0.8 epochs/min; 2 left -> 150 s
    assert progress.line(1300.0, [b]) == (
        "[progress] 28/30 epochs (93.3 %); 0.8 epochs/min over 20 min; about 2 min left; running: pher seed 0 8/10"
    )
    with pytest.raises(ValueError, match="period_s must be > 0"):
        GridProgress({}, 0.0, 0.0)


CHILD = (
    "import sys, time\n"
    "from pathlib import Path\n"
    "path = Path(sys.argv[1]) / 'progress.csv'\n"
    "path.write_text('epoch,env_steps\\n')\n"
    "for epoch in range(1, 4):\n"
    "    time.sleep(0.4)\n"
    "    with open(path, 'a') as handle:\n"
    "        handle.write(f'{epoch},{epoch * 1000}\\n')\n"
)


def test_run_jobs_reports_progress_between_polls_of_real_processes(tmp_path: Path) -> None:
    jobs = [
        Job(f"run {k}", tmp_path / f"run{k}", (sys.executable, "-c", CHILD, str(tmp_path / f"run{k}")))
        for k in range(2)
    ]
    for job in jobs:
        job.folder.mkdir()
    import time

    progress = GridProgress({job.folder: (job.label, 3) for job in jobs}, 0.5, time.monotonic())
    lines: list[str] = []
    assert run_jobs(jobs, parallel=2, report=lines.append, poll_s=0.05, progress=progress) == []
    progress_lines = [line for line in lines if line.startswith("[progress]")]
    assert progress_lines, lines
    assert all("/6 epochs" in line for line in progress_lines)
    assert sum(line.startswith("[ok]") for line in lines) == 2
    assert progress.done() == 6
