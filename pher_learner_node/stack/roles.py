"""What one ``run_stack`` host runs (its role) and how sims on several hosts are named (ROS-free).

One run can span hosts: a **learner host** (``--role learner``) runs the learner, the policy, the eval
sim(s) and ``--num-sims`` training sims of its own (0 allowed); each **sim host** (``--role sims``) runs
only training sims that join it. ``--role all`` (the default) is the single-host stack. Hosts of one run
share a ``--run-id``; every sim of a multi-host run is named

    <run_id>_<host>_<env base>_<index>        e.g. r1_lab2_fetch_reach_0     (training)
    <run_id>_<host>_<env base>_eval           e.g. r1_lab1_fetch_reach_eval  (evaluation)

so sim ids (and their topics ``/pher/<sim_id>/…``) are unique across hosts, episode ids never collide
(episodes are keyed by (sim, episode)), the learner and policy discover only their run's sims (the
``<run_id>_`` prefix), and the learner can count episodes per host (:func:`sim_host`). A single-host
run keeps its short names (``fetch_reach_0``); all its episodes count for the learner's own host.
"""

from __future__ import annotations

import re
import socket
from enum import Enum

from pher_msgs_py.topics import SIM_ID_PATTERN

RUN_ID_PATTERN = re.compile(r"^[a-z](?:[a-z0-9]|_(?!_)){0,15}(?<!_)$")
HOST_LABEL_PATTERN = re.compile(r"^[a-z](?:[a-z0-9]|_(?!_)){0,19}(?<!_)$")
MAX_HOST_LABEL = 20
EVAL_SUFFIX = "eval"


class StackRole(Enum):
    """What one run_stack process starts."""

    ALL = "all"
    """Learner, policy, eval sim(s) and the training sims, on this host (the default)."""
    LEARNER = "learner"
    """Learner, policy, eval sim(s) and ``--num-sims`` (may be 0) training sims; more sims join from sim hosts."""
    SIMS = "sims"
    """Only ``--num-sims`` training sims (respawned), joining the learner host of the same ``--run-id``."""

    @property
    def distributed(self) -> bool:
        return self is not StackRole.ALL


def sim_base_name(env_id: str) -> str:
    """``FetchReach-v4`` → ``fetch_reach``; ``HandManipulateBlockRotateZ-v1`` → ``hand_manipulate_block_rotate_z``;
    ``PointMaze_UMaze-v3`` → ``point_maze_u_maze`` (a ``MODULE:`` prefix is left out; runs of ``_`` become one,
    as ROS names allow no ``__``)."""
    name = env_id.rpartition(":")[2].split("-")[0]
    out = []
    for i, char in enumerate(name):
        if char.isupper() and i:
            out.append("_")
        out.append(char.lower() if char.isalnum() else "_")
    return re.sub("_+", "_", "".join(out)).strip("_")[:40]


def check_run_id(run_id: str, what: str = "--run-id") -> str:
    if not RUN_ID_PATTERN.match(run_id):
        raise ValueError(f"{what} {run_id!r} must be 1-16 of a-z, 0-9, single '_', starting with a letter (e.g. 'r1')")
    return run_id


def check_host_label(label: str, what: str = "--host-label") -> str:
    if not HOST_LABEL_PATTERN.match(label):
        raise ValueError(f"{what} {label!r} must be 1-{MAX_HOST_LABEL} of a-z, 0-9, single '_', starting with a letter")
    return label


def host_label(hostname: str | None = None) -> str:
    """A ROS-name-safe label of a host name: ``Lab-PC.02.local`` → ``lab_pc``; ``42box`` → ``h42box``."""
    name = (hostname if hostname is not None else socket.gethostname()).split(".")[0].lower()
    label = re.sub(r"_+", "_", re.sub(r"[^a-z0-9]", "_", name)).strip("_")
    if not label or not label[0].isalpha():
        label = f"h{label}"
    return label[:MAX_HOST_LABEL].rstrip("_")


def training_sim_id(run_id: str, host: str, env_id: str, index: int) -> str:
    return _checked(f"{run_id}_{host}_{sim_base_name(env_id)}_{index}")


def eval_sim_id(run_id: str, host: str, env_id: str, index: int = 0) -> str:
    return _checked(f"{run_id}_{host}_{sim_base_name(env_id)}_{EVAL_SUFFIX}{'' if index == 0 else index}")


def batch_process_id(sims_base: str, index: int) -> str:
    """The id of training sim process ``index`` when sims are packed several to a process: the sims' id
    without its index, then ``b<index>`` (``fetch_push`` → ``fetch_push_b0``; ``r1_lab2_fetch_push_b0``)."""
    return _checked(f"{sims_base}_b{index}")


def run_prefix(run_id: str) -> str:
    """Sims whose id starts with this belong to the run (every sim when ``run_id`` is empty)."""
    return f"{run_id}_" if run_id else ""


def sim_host(sim_id: str, run_id: str, env_id: str, default: str) -> str:
    """The host label inside a multi-host sim id (see the module docstring), else ``default``."""
    if not run_id:
        return default
    pattern = (
        rf"^{re.escape(run_prefix(run_id))}(?P<host>.+)_{re.escape(sim_base_name(env_id))}_(?:\d+|{EVAL_SUFFIX}\d*)$"
    )
    match = re.match(pattern, sim_id)
    return match.group("host") if match else default


def _checked(sim_id: str) -> str:
    if not SIM_ID_PATTERN.match(sim_id):
        raise ValueError(f"sim id {sim_id!r} is too long or not a ROS name token: use a shorter --run-id/--host-label")
    return sim_id
