"""limit_blas_threads: the loaded OpenBLAS is set to one thread from inside the process, where the environment
variable is too late (numpy has loaded the library)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from pher_learner_node.policy.blas_threads import limit_blas_threads, loaded_openblas


def test_the_loaded_openblas_is_set_to_one_thread_after_numpy_started_with_more() -> None:
    """A policy node started by hand (no OPENBLAS_NUM_THREADS=1, which run_stack sets) runs its 8-row actor
    products on one OpenBLAS thread; OpenBLAS's threads cost 7x the CPU of one on a busy CPU (blas_threads.py)."""
    script = (
        "import numpy\n"
        "from pher_learner_node.policy.blas_threads import limit_blas_threads, loaded_openblas\n"
        "assert loaded_openblas(), 'numpy without OpenBLAS'\n"
        "print(limit_blas_threads(1))\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    env["OPENBLAS_NUM_THREADS"] = "2"  # what a 2-core machine gives by default, and more elsewhere
    result = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=60,
                            check=False)  # fmt: skip
    assert result.returncode == 0 and result.stdout.strip() == "1", result.stdout + result.stderr


def test_no_openblas_means_nothing_changes(tmp_path: Path) -> None:
    maps = tmp_path / "maps"
    maps.write_text("7f00-7f01 r-xp 00000000 08:01 1 /usr/lib/libc.so.6\n")
    assert loaded_openblas(maps) == [] and loaded_openblas(tmp_path / "missing") == []
    with pytest.raises(ValueError, match="threads must be >= 1"):
        limit_blas_threads(0)
