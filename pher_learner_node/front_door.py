"""Up-front checks of what a user typed, shared by every entry point (run_stack, evaluate, export,
train_local, compare, config_search).

Each check raises :class:`FrontDoorError` with one line naming the option and the problem; the entry
point prints it and exits with :attr:`~pher_msgs_py.exit_codes.ExitCode.CONFIG_ERROR` (2) before it starts any process or
writes anything else. The supervisor treats a child's exit code 2 the same way: a config error,
never respawned (:mod:`pher_learner_node.stack.supervisor`).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from pher_learner_node.run_folder import CHECKPOINT_NAME


class FrontDoorError(ValueError):
    """Bad user input (env id, path, file); the message is the one line to print."""


def check_env_id(env_id: str, what: str = "--env", module: str = "") -> str:
    """``env_id`` if it names a goal env this stack serves (importing ``module`` first, or the ``MODULE:`` of
    ``env_id``), else FrontDoorError naming the rule it breaks (:mod:`pher_sim_node.envs`)."""
    from pher_sim_node.envs import UnsupportedEnvError
    from pher_sim_node.envs import check_env_id as check_served

    try:
        check_served(env_id, module)
    except UnsupportedEnvError as error:
        raise FrontDoorError(f"{what}: {error}") from None
    return env_id


def add_env_arguments(parser: argparse.ArgumentParser, required: bool = True, env_help: str = "") -> None:
    """``--env ID`` (or ``MODULE:ID``) and ``--env-module MODULE``, as every entry point that makes an env takes them."""
    parser.add_argument("--env", required=required, default=None,
                        help=env_help or "registered gymnasium goal env id (or MODULE:ID), e.g. FetchPush-v4")  # fmt: skip
    parser.add_argument("--env-module", default="", metavar="MODULE",
                        help="module imported before the env is made (it registers --env); every process that "
                        "makes the env imports it")  # fmt: skip


def check_output_dir(path: Path, what: str = "--out") -> Path:
    """Create ``path`` (and its parents) and prove it writable with a probe file; FrontDoorError if not."""
    if path.exists() and not path.is_dir():
        raise FrontDoorError(f"{what} {path}: exists and is not a folder")
    probe = path / f".pher-write-probe-{os.getpid()}"
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as error:
        raise FrontDoorError(f"{what} {path}: cannot create or write there ({error.strerror or error})") from None
    return path


def check_no_earlier_run(path: Path, what: str = "--out") -> Path:
    """``path`` holds no earlier run's checkpoint: a new run there would overwrite it, its CSV and its config at
    the first epoch (``--resume`` continues such a run instead); FrontDoorError if it does."""
    if (path / CHECKPOINT_NAME).exists():
        raise FrontDoorError(
            f"{what} {path} holds the checkpoint of an earlier run: --resume continues it, or choose another {what}"
        )
    return path


def check_output_file(path: Path, what: str = "--out") -> Path:
    """``path``'s folder is writable (created if needed) and ``path`` is not a folder."""
    if path.is_dir():
        raise FrontDoorError(f"{what} {path}: is a folder, expected a file name")
    check_output_dir(path.parent if str(path.parent) else Path("."), what)
    return path


def check_input_file(path: Path, what: str) -> Path:
    """``path`` is an existing, readable file."""
    if not path.exists():
        raise FrontDoorError(f"{what} {path}: no such file")
    if not path.is_file():
        raise FrontDoorError(f"{what} {path}: is not a file")
    if not os.access(path, os.R_OK):
        raise FrontDoorError(f"{what} {path}: not readable")
    return path


def check_new_or_empty_dir(path: Path, what: str) -> Path:
    """``path`` is an empty folder, or does not exist yet and could be made (it and its missing parents are made,
    probed and removed again: nothing is left behind)."""
    if path.exists():
        if not path.is_dir() or any(path.iterdir()):
            raise FrontDoorError(f"{what} {path}: must be a new or empty folder")
        return check_output_dir(path, what)
    missing = [path, *(parent for parent in path.parents if not parent.exists())]
    try:
        check_output_dir(path, what)
    finally:
        for folder in missing:  # deepest first
            if folder.is_dir():
                folder.rmdir()
    return path
