"""Reserve a ROS domain id no other live test process on this host holds."""

from __future__ import annotations

import fcntl
import os
import random
import tempfile
from typing import IO

_held: list[IO[bytes]] = []


def reserve_domain_id(low: int = 1, high: int = 101) -> int:
    """Lock ``<tmp>/pher_ros_domains/<id>.lock`` for the first free id; the lock lives as long as the process."""
    if _held:
        return int(os.path.basename(_held[0].name).split(".")[0])
    directory = os.path.join(tempfile.gettempdir(), "pher_ros_domains")
    os.makedirs(directory, exist_ok=True)
    candidates = list(range(low, high + 1))
    random.Random(os.getpid()).shuffle(candidates)
    for domain in candidates:
        handle = open(os.path.join(directory, f"{domain}.lock"), "wb")  # noqa: SIM115 - held for the process lifetime
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            continue
        _held.append(handle)
        return domain
    raise RuntimeError(f"all ROS domain ids {low}..{high} are held by other test processes")
