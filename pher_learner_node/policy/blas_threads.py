"""One BLAS thread for the policy's numpy actor, however the node was started.

The actor multiplies a few rows (one per sim waiting) by 256×256 weights. OpenBLAS, numpy's BLAS, splits a
product over its threads once it is large enough, and at 8 rows it is: on a 2-core AVX2-only AMD EPYC, with both cores
busy (the sims and the learner beside it, as in every stack), an 8-row forward of the default actor took
634 µs of process CPU with OpenBLAS's 2 threads against 93 µs with one, and a policy core acting for 8 envs
spent 527 µs per env step in the actor instead of 47 (`OPENBLAS_NUM_THREADS` unset against 1).
run_stack and the benchmarks set ``OPENBLAS_NUM_THREADS=1`` for their nodes, but a node started by hand
(``pher-policy-node``) would not have it, and by the time the node's code runs numpy has loaded OpenBLAS, so
the variable is too late: :func:`limit_blas_threads` asks the loaded library itself, through its
``*_set_num_threads`` entry point.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from pathlib import Path
from typing import Any

SYMBOL_PREFIXES = ("scipy_openblas", "openblas")
"""numpy's wheels ship ``scipy_openblas`` (symbols with a ``64_`` suffix in the ILP64 build); a system numpy
links ``openblas`` itself."""
SYMBOL_SUFFIXES = ("64_", "")


def loaded_openblas(maps: Path = Path("/proc/self/maps")) -> list[Path]:
    """The OpenBLAS shared libraries mapped into this process (Linux); empty where none is, or elsewhere."""
    try:
        lines = maps.read_text().splitlines()
    except OSError:
        return []
    found = {line.split()[-1] for line in lines if "openblas" in line.lower() and ".so" in line}
    return sorted(Path(path) for path in found)


def _entry(library: ctypes.CDLL, verb: str) -> Callable[..., Any] | None:
    for prefix in SYMBOL_PREFIXES:
        for suffix in SYMBOL_SUFFIXES:
            function: Callable[..., Any] | None = getattr(library, f"{prefix}_{verb}_num_threads{suffix}", None)
            if function is not None:
                return function
    return None


def limit_blas_threads(threads: int = 1) -> int | None:
    """Set every loaded OpenBLAS to ``threads`` threads; returns the count one reports after, or None when no
    OpenBLAS is loaded (import numpy first) or it has no such entry point (then nothing changes)."""
    if threads < 1:
        raise ValueError(f"threads must be >= 1, got {threads}")
    reported: int | None = None
    for path in loaded_openblas():
        try:
            library = ctypes.CDLL(str(path))
        except OSError:
            continue
        setter, getter = _entry(library, "set"), _entry(library, "get")
        if setter is None or getter is None:
            continue
        setter(ctypes.c_int(threads))
        reported = int(getter())
    return reported
