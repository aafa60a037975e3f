"""Fast DDS shared-memory leftovers in /dev/shm: find them and remove those whose owner is dead.

Fast DDS' shared-memory transport creates, per participant, a *segment* (``fastrtps_<16 hex>`` plus its
lock file ``fastrtps_<16 hex>_el``) and, per listening *port*, ``fastrtps_port<N>`` with ``_el`` (or
``_sl``) and the semaphore ``sem.fastrtps_port<N>_mutex``. A live owner holds an exclusive ``flock`` on
the lock file; the kernel drops it when the process dies, however it dies. A process that is SIGKILLed
never unlinks its files, so they pile up (hundreds after many runs).

:func:`clean_zombies` applies the rule of ``fastdds shm clean`` (the Fast DDS CLI, whose wheel binary
needs ``LD_LIBRARY_PATH`` for its libraries): a segment or port whose lock file can be locked is
unused and is removed, with its companions. It can be limited to entries that were not there before
(``keep``, a :func:`snapshot` taken earlier: ``run_stack`` removes only what its own run left), and it
leaves lock files younger than ``min_age_s`` alone (a participant that is just starting creates the
file a moment before it locks it).

A port can also be left *without* a lock file (a sender creates the port it writes to; a listener that
closes removes only its lock): ``fastdds shm clean`` never removes those. :func:`clean_zombies` removes
such a port and its semaphore when no process maps or holds open either file, read from every
``/proc/<pid>/maps`` and ``/proc/<pid>/fd`` (every user of a segment maps it). A process that cannot be
inspected is assumed not to use them: without root that is another user's process, and /dev/shm's sticky
bit keeps us from removing another user's files anyway; here, as root, it is only pid 1 (the container's
init, which runs no DDS).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

SHM_DIRECTORY = Path("/dev/shm")
SEGMENT_LOCK = re.compile(r"^fastrtps_[0-9a-z]{16}_(el|sl)$")
PORT_LOCK = re.compile(r"^fastrtps_port\d{1,5}_(el|sl)$")
PORT = re.compile(r"^fastrtps_port\d{1,5}$")
FASTDDS_FILE = re.compile(r"^(sem\.)?fastrtps_")


@dataclass
class CleanReport:
    removed: list[str] = field(default_factory=list)
    segments_in_use: int = 0
    ports_in_use: int = 0
    zombie_segments: int = 0
    zombie_ports: int = 0


def fastdds_files(directory: Path = SHM_DIRECTORY) -> set[str]:
    """Names of every Fast DDS file in ``directory`` (segments, ports, their locks and semaphores)."""
    try:
        return {name for name in os.listdir(directory) if FASTDDS_FILE.match(name)}
    except FileNotFoundError:
        return set()


snapshot = fastdds_files


def lock_is_held(path: Path) -> bool:
    """Whether a live process holds the lock file (True also when it cannot be opened: leave it alone)."""
    try:
        with path.open("ab") as handle:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            fcntl.flock(handle, fcntl.LOCK_UN)
    except OSError:
        return True
    return False


def files_in_use(directory: Path = SHM_DIRECTORY, ignore_pids: frozenset[int] = frozenset()) -> set[tuple[int, int]]:
    """``(device, inode)`` of every file under ``directory`` that a process we may inspect (but ``ignore_pids``)
    maps or holds open. By identity, not name: another mount namespace's /dev/shm has files of the same names."""
    prefix = str(directory.resolve()) + "/"
    used: set[tuple[int, int]] = set()
    for pid in (p for p in os.listdir("/proc") if p.isdigit() and int(p) not in ignore_pids):
        try:
            with open(f"/proc/{pid}/maps") as maps:
                for line in maps:
                    fields = line.split(maxsplit=5)
                    if len(fields) == 6 and fields[5].startswith(prefix):
                        major, minor = (int(x, 16) for x in fields[3].split(":"))
                        used.add((os.makedev(major, minor), int(fields[4])))
            for fd in os.listdir(f"/proc/{pid}/fd"):
                with contextlib.suppress(OSError):
                    if os.readlink(f"/proc/{pid}/fd/{fd}").startswith(prefix):
                        status = os.stat(f"/proc/{pid}/fd/{fd}")
                        used.add((status.st_dev, status.st_ino))
        except (FileNotFoundError, PermissionError, ProcessLookupError):
            continue  # exited meanwhile, or not ours to inspect (see the module docstring)
    return used


def _identity(path: Path) -> tuple[int, int] | None:
    try:
        status = path.stat()
    except FileNotFoundError:
        return None
    return status.st_dev, status.st_ino


def _companions(lock_name: str, port: bool) -> list[str]:
    base = lock_name[:-3]
    return [lock_name, base, f"sem.{base}_mutex"] if port else [lock_name, base]


def clean_zombies(
    directory: Path = SHM_DIRECTORY,
    keep: set[str] | None = None,
    min_age_s: float = 1.0,
    dry_run: bool = False,
    ignore_own_process: bool = False,
) -> CleanReport:
    """Remove unused Fast DDS segments and ports (see the module docstring); ``keep``: names never touched.

    ``ignore_own_process``: this process's own mappings do not count as use (a caller whose ROS contexts are
    all shut down: Fast DDS keeps the port segments it used mapped until the process exits).
    """
    report = CleanReport()
    now = time.time()
    for name in sorted(fastdds_files(directory)):
        port = bool(PORT_LOCK.match(name))
        if not port and not SEGMENT_LOCK.match(name):
            continue
        lock = directory / name
        try:
            young = now - lock.stat().st_mtime < min_age_s
        except FileNotFoundError:
            continue
        if (keep is not None and name in keep) or young or lock_is_held(lock):
            if port:
                report.ports_in_use += 1
            else:
                report.segments_in_use += 1
            continue
        if port:
            report.zombie_ports += 1
        else:
            report.zombie_segments += 1
        for companion in _companions(name, port):
            if keep is not None and companion in keep:
                continue
            path = directory / companion
            if dry_run:
                if path.exists():
                    report.removed.append(companion)
                continue
            try:
                path.unlink()
                report.removed.append(companion)
            except FileNotFoundError:
                pass
            except OSError:
                continue
    ignore = frozenset({os.getpid()}) if ignore_own_process else frozenset()
    _clean_lockless_ports(directory, keep, now, min_age_s, dry_run, report, ignore)
    return report


def _clean_lockless_ports(
    directory: Path,
    keep: set[str] | None,
    now: float,
    min_age_s: float,
    dry_run: bool,
    report: CleanReport,
    ignore_pids: frozenset[int],
) -> None:
    names = fastdds_files(directory)
    candidates = [
        n for n in sorted(names)
        if PORT.match(n) and f"{n}_el" not in names and f"{n}_sl" not in names and (keep is None or n not in keep)
    ]  # fmt: skip
    if not candidates:
        return
    used = files_in_use(directory, ignore_pids)
    for name in candidates:
        files = [name, f"sem.{name}_mutex"]
        try:
            young = now - (directory / name).stat().st_mtime < min_age_s
        except FileNotFoundError:
            continue
        if young or any(_identity(directory / f) in used for f in files):
            report.ports_in_use += 1
            continue
        report.zombie_ports += 1
        for file in files:
            path = directory / file
            if (keep is not None and file in keep) or not path.exists():
                continue
            if not dry_run:
                with contextlib.suppress(FileNotFoundError):
                    path.unlink()
            report.removed.append(file)
