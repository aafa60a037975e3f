"""``python scripts/run_stack.py``: train with N sims, an eval sim, the policy and the learner as processes.

    python scripts/run_stack.py                                   # FetchPush-v4, pher, config/stack.yaml
    python scripts/run_stack.py --env FetchReach-v4 --epochs 5    # the quick demo (config/env/FetchReach-v4.yaml)
    python scripts/run_stack.py --out runs/x --resume             # continue runs/x from its checkpoint

Every LearnerConfig field is also an option (``--replay.alpha 0.5``, ``--ddpg.batch_size 512``…).
The run folder (``--out``, default ``runs/<time>_<env>_<replay>``) gets ``params.yaml`` and
``run_config.json`` (the resolved config), ``logs/<node>.log``, ``progress.csv`` (one row per epoch,
written by the learner), ``checkpoint.pt``, ``supervisor.json`` (pids, respawns, exit codes),
``summary.json`` and, at the end, ``success.png``. At the end it also removes the Fast DDS files its run
left in /dev/shm whose owner is dead (a SIGKILLed child's; :mod:`pher_msgs_py.shm`). Ctrl-C (SIGINT) or
SIGTERM stops every node cleanly: the learner writes its checkpoint; exit code 0. A crashed sim, policy or learner is respawned
(``--max-respawns``; the learner resumes from its checkpoint; the recorder of ``--record`` appends a new
split, and the messages it missed meanwhile are counted in summary.json's ``dropped_messages``).

Several hosts (docs/scale_out.md): ``--role learner --run-id ID`` on one host, ``--role sims --run-id ID``
on each other host (same ``--env``/``--epochs``; sims hosts stop when the learner reports its last epoch),
``--discovery subnet`` (or ``static``/``server``) and a shared key (``PHER_STACK_KEY`` or ``--key-file``).
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import math
import os
import sys
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

from pher_learner_node.config import LearnerConfig, seed_of_test_episode
from pher_learner_node.front_door import check_env_id, check_new_or_empty_dir, check_no_earlier_run, check_output_dir
from pher_learner_node.params import add_arguments, overrides_from_args
from pher_learner_node.run_folder import PROGRESS_NAME, SUCCESS_PLOT_NAME, SUMMARY_NAME
from pher_learner_node.stack import roles
from pher_learner_node.stack.roles import StackRole, sim_base_name
from pher_learner_node.stack.settings import CONFIG_DIR, SettingsError, StackSettings, resolve
from pher_learner_node.stack.settings import overlay_path as settings_overlay
from pher_learner_node.stack.supervisor import ArgvFactory, ChildRole, ChildSpec, Supervisor
from pher_msgs_py.exit_codes import ExitCode
from pher_msgs_py.ros_env import DiscoveryMode, discovery_environment, ensure_ros_isolation
from pher_msgs_py.stack_key import KEY_FILE_VARIABLE, KEY_VARIABLE, StackKeyError, load_stack_key

ALIASES = {"--env": "train.env_id", "--env-module": "train.env_module", "--replay": "replay.mode", "--seed": "train.seed",
           "--epochs": "train.epochs"}  # fmt: skip
EPISODE_ID_STRIDE = 1_000_000
"""A respawned sim starts its episode ids at ``respawns · EPISODE_ID_STRIDE`` (never reused)."""
RECORDER_MODULE = Path(__file__).resolve().parents[2] / "pher_msgs_py" / "tools" / "record.py"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="run_stack.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
        allow_abbrev=False,
    )  # fmt: skip
    parser.add_argument("--num-sims", type=int, default=None, help="training sims (default: config/stack.yaml)")
    parser.add_argument("--envs-per-process", type=int, default=None, metavar="N",
                        help="training sims per sim process, sharing one step batch and one command batch per "
                             "round (default: config/stack.yaml, 1: a process per sim)")  # fmt: skip
    parser.add_argument("--out", type=Path, default=None, help="run folder (default: runs/<time>_<env>_<replay>)")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    parser.add_argument("--record", type=Path, default=None, metavar="DIR", help="also record a rosbag2 bag into DIR")
    parser.add_argument(
        "--discovery",
        choices=[d.value for d in DiscoveryMode],
        default="localhost",
        help="DDS discovery of every node (default: localhost; subnet multicasts on the LAN; "
        "static: unicast to --peers; server: a Fast DDS discovery server, --discovery-server)",
    )
    parser.add_argument("--peers", default=None, metavar="IP[;IP...]", help="--discovery static: the other hosts")
    parser.add_argument(
        "--discovery-server",
        default=None,
        metavar="IP:PORT",
        help="--discovery server: the address of `scripts/discovery_server.py`",
    )
    parser.add_argument(
        "--role",
        choices=[r.value for r in StackRole],
        default=StackRole.ALL.value,
        help="all: the whole stack here (default); learner: learner, policy, eval sim(s) and "
        "--num-sims (>= 0) sims; sims: only --num-sims training sims joining the learner host",
    )
    parser.add_argument("--run-id", default=None, help="--role learner/sims: the run's id, shared by its hosts")
    parser.add_argument("--host-label", default=None, help="this host's label in sim ids (default: from the hostname)")
    parser.add_argument("--key-file", type=Path, default=None,
                        help="file (mode 0600) holding the key that signs the weights (else PHER_STACK_KEY); "
                             "required with any discovery but localhost")  # fmt: skip
    parser.add_argument("--max-respawns", type=int, default=None, help="respawns allowed per sim/policy")
    parser.add_argument("--config-dir", type=Path, default=CONFIG_DIR, help="folder of stack.yaml, policy.yaml, env/")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--no-plot", action="store_true", help="no success.png at the end")
    add_arguments(parser, LearnerConfig, ALIASES)
    return parser


def ros_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(str(v) for v in value) + "]"
    return str(value)


class Stack:
    """The children of one run and the argv of each."""

    def __init__(
        self,
        settings: StackSettings,
        run_dir: Path,
        resume: bool,
        record: Path | None,
        role: StackRole = StackRole.ALL,
        run_id: str = "",
        host: str = "",
    ) -> None:
        self.settings = settings
        self.run_dir = run_dir
        config = settings.learner_config
        env_id = config.train.env_id
        base = sim_base_name(env_id)
        self.role, self.run_id, self.host = role, run_id, host
        if role.distributed:
            self.sim_ids = [roles.training_sim_id(run_id, host, env_id, i) for i in range(settings.num_sims)]
            eval_sims = 0 if role is StackRole.SIMS else settings.eval_sims
            self.eval_sim_ids = [roles.eval_sim_id(run_id, host, env_id, i) for i in range(eval_sims)]
        else:
            self.sim_ids = [f"{base}_{i}" for i in range(settings.num_sims)]
            self.eval_sim_ids = [f"{base}_eval{'' if i == 0 else i}" for i in range(settings.eval_sims)]
        self.params_file = run_dir / "params.yaml"
        self.resume = resume
        self.record = record

    def _sim_argv(self, sim_id: str, seed: int, respawns: int) -> list[str]:
        params = {
            "env_id": self.settings.learner_config.train.env_id,
            **({"env_module": module} if (module := self.settings.learner_config.train.env_module) else {}),
            "sim_id": sim_id,
            "seed": seed + 100 * respawns,
            "first_episode": respawns * EPISODE_ID_STRIDE,
            **self.settings.sim_params,
        }
        # A unique node name per sim: parameter services of several sims must not collide in one domain.
        argv = [sys.executable, "-m", "pher_sim_node", "--ros-args", "-r", f"__node:=sim_{sim_id}"]
        for name, value in params.items():
            argv += ["-p", f"{name}:={ros_value(value)}"]
        return argv

    def _sim_argv_at(self, sim_id: str, seed: int, respawns: int) -> list[str]:
        return self._sim_argv(sim_id, seed, respawns)

    def _batch_argv_at(self, batch_id: str, sim_ids: list[str], seed: int, respawns: int) -> list[str]:
        """A sim process for ``sim_ids`` (env ``j`` seeded ``seed + j``: the seeds their own processes would get)."""
        return [*self._sim_argv(batch_id, seed, respawns), "-p", f"batch_sim_ids:={ros_value(sim_ids)}"]

    def sim_processes(self, first_index: int = 0) -> list[tuple[str, list[str], int]]:
        """``(process name, its sim ids, index of its first sim)`` per training sim process.

        With ``envs_per_process`` N > 1 the training sims are packed N to a process, named like a sim with
        ``b<k>`` for its index (``fetch_push_b0``); a respawn restarts all its envs, so it loses each of their
        open episodes. A sim left over on its own (the last of an odd count with N = 2) gets a process of its
        own, as with N = 1."""
        per = self.settings.envs_per_process
        base = self.sim_ids[0].rsplit("_", 1)[0] if self.sim_ids else ""
        out = []
        for k, start in enumerate(range(0, len(self.sim_ids), per)):
            group = self.sim_ids[start : start + per]
            name = group[0] if len(group) == 1 else roles.batch_process_id(base, k)
            out.append((name, group, first_index + start))
        return out

    def _training_sim_specs(self, seed: int, first_index: int = 0) -> list[ChildSpec]:
        out = []
        for name, sim_ids, index in self.sim_processes(first_index):
            argv: ArgvFactory = (
                functools.partial(self._sim_argv_at, name, seed + index)
                if len(sim_ids) == 1
                else functools.partial(self._batch_argv_at, name, sim_ids, seed + index)
            )
            out.append(ChildSpec(name, ChildRole.SIM, argv))
        return out

    def _seed_offset(self) -> int:
        """Sim hosts' sims get seeds apart from the learner host's (a stable hash of the host label)."""
        if not self.host:
            return 0
        return 100 + int.from_bytes(hashlib.sha256(self.host.encode()).digest()[:2], "little") % 800

    def _node_argv(self, module: str, extra: dict[str, Any]) -> list[str]:
        argv = [sys.executable, "-m", module, "--ros-args", "--params-file", str(self.params_file)]
        for name, value in extra.items():
            argv += ["-p", f"{name}:={ros_value(value)}"]
        return argv

    def _learner_resumes(self, respawns: int) -> bool:
        """--resume, or a respawned learner with a checkpoint to continue from."""
        return self.resume or (respawns > 0 and (self.run_dir / "checkpoint.pt").is_file())

    def specs(self) -> list[ChildSpec]:
        seed = self.settings.learner_config.train.seed
        # A learner host discovers its run's sims (its own and the sim hosts'); a single host names them.
        ids: dict[str, Any] = {"run_id": self.run_id} if self.role.distributed else {"sim_ids": self.sim_ids}
        if self.eval_sim_ids:
            ids["eval_sim_ids"] = self.eval_sim_ids
        if self.role is StackRole.SIMS:
            return self._training_sim_specs(seed * 1000, self._seed_offset())
        learner_ids = {**ids, "host_label": self.host} if self.host else ids
        specs = [
            ChildSpec(
                "learner", ChildRole.LEARNER,
                lambda r: self._node_argv("pher_learner_node.learner.node",
                                          {**learner_ids, "out_dir": str(self.run_dir),
                                           "resume": self._learner_resumes(r)}),
                stop_timeout_s=120.0,
            ),
            ChildSpec("policy", ChildRole.POLICY,
                      lambda r: self._node_argv("pher_learner_node.policy.node", {**ids, "seed": seed * 1000 + 7 + r})),
        ]  # fmt: skip
        specs.extend(self._training_sim_specs(seed * 1000))
        for i, sim_id in enumerate(self.eval_sim_ids):
            specs.append(ChildSpec(sim_id, ChildRole.EVAL_SIM,
                                   functools.partial(self._sim_argv_at, sim_id, seed_of_test_episode(seed, i))))  # fmt: skip
        if self.record is not None:
            record = self.record
            specs.append(ChildSpec("recorder", ChildRole.RECORDER,
                                   lambda r: [sys.executable, "-m", "pher_msgs_py.tools.record", str(record)]
                                   + (["--append"] if r else []),
                                   stop_timeout_s=30.0))  # fmt: skip
        return specs


def default_run_dir(settings: StackSettings) -> Path:
    config = settings.learner_config
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{stamp}_{config.train.env_id}_{config.replay.mode.value}_seed{config.train.seed}"


def prepare(args: argparse.Namespace) -> tuple[StackSettings, Path]:
    overrides = overrides_from_args(args, LearnerConfig)
    stack_overrides = {
        "num_sims": args.num_sims, "envs_per_process": args.envs_per_process, "max_respawns": args.max_respawns,
    }  # fmt: skip
    if args.resume:
        if args.out is None:
            raise SettingsError("--resume needs --out DIR (the run folder to continue)")
        saved = args.out / "run_config.json"
        if not (saved.is_file() and (args.out / "checkpoint.pt").is_file()):
            raise SettingsError(f"--resume: {args.out} has no run_config.json and checkpoint.pt")
        settings = StackSettings.from_json(json.loads(saved.read_text()))
        if "train.epochs" in overrides:
            from pher_learner_node.params import unflatten

            settings.learner_config = unflatten(
                LearnerConfig, {"train.epochs": overrides["train.epochs"]}, base=settings.learner_config
            )
        ignored = {k: v for k, v in overrides.items() if k != "train.epochs"}
        if ignored:
            print(f"--resume keeps the run's config; ignoring {ignored}", file=sys.stderr)
        return settings, args.out
    env_id = overrides.pop("train.env_id", None)
    min_sims = 0 if args.role == StackRole.LEARNER.value else 1  # a learner host may leave all sims to sim hosts
    settings = resolve(
        str(env_id) if env_id is not None else None, overrides, stack_overrides, args.config_dir, min_sims=min_sims
    )
    return settings, args.out if args.out is not None else default_run_dir(settings)


def distribution(args: argparse.Namespace) -> tuple[StackRole, str, str, dict[str, str]]:
    """Role, run id, host label and the discovery + key variables of the children; ValueError when wrong.

    A key (``--key-file`` or ``PHER_STACK_KEY``) is required with every discovery but localhost: the
    weights are then signed by the learner and verified by the policy (pher_msgs_py/stack_key.py).
    """
    role = StackRole(args.role)
    mode = DiscoveryMode(args.discovery)
    variables = discovery_environment(mode, args.peers, args.discovery_server)
    if args.key_file is not None:
        variables[KEY_FILE_VARIABLE] = str(args.key_file.resolve())
        variables[KEY_VARIABLE] = ""  # the file wins over an inherited key (an empty PHER_STACK_KEY is unset)
    key = load_stack_key({**os.environ, **variables})  # what every child will load
    if key is None and mode is not DiscoveryMode.LOCALHOST:
        raise StackKeyError(
            f"--discovery {mode.value} lets other hosts publish weights: give a key (--key-file FILE with mode 0600, "
            "or PHER_STACK_KEY), the same on every host of the run"
        )
    if role.distributed:
        if args.run_id is None:
            raise ValueError(f"--role {role.value} needs --run-id ID (the same on every host of the run)")
        run_id = roles.check_run_id(args.run_id)
        host = roles.check_host_label(args.host_label) if args.host_label else roles.host_label()
        return role, run_id, host, variables
    if args.run_id is not None or args.host_label is not None:
        raise ValueError("--run-id and --host-label go with --role learner or --role sims")
    return role, "", "", variables


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        role, run_id, host, variables = distribution(args)
        settings, run_dir = prepare(args)
        train = settings.learner_config.train
        check_env_id(train.env_id, module=train.env_module)  # before any child starts (they would exit 2)
        overlay = settings_overlay(args.config_dir, train.env_id)
        if not args.resume and not overlay.is_file():
            print(f"run_stack: no task overlay {overlay}: the default learner config applies", file=sys.stderr)
        if args.record is not None:
            check_new_or_empty_dir(args.record, "--record")
        if not args.resume:
            check_no_earlier_run(run_dir)
        check_output_dir(run_dir)  # last: it creates the run folder
    except (SettingsError, ValueError) as error:  # FrontDoorError is a ValueError
        print(f"run_stack: {error}", file=sys.stderr)
        return ExitCode.CONFIG_ERROR
    if args.record is not None and not RECORDER_MODULE.is_file():
        print("run_stack: --record is not available yet (pher_msgs_py/tools/record.py is missing)", file=sys.stderr)
        return ExitCode.CONFIG_ERROR
    if args.record is not None and args.record.exists() and any(args.record.iterdir()):
        print(f"run_stack: --record {args.record} must be a new or empty folder", file=sys.stderr)
        return ExitCode.CONFIG_ERROR
    run_dir.mkdir(parents=True, exist_ok=True)
    settings.write(run_dir)
    env = {**os.environ, **variables}
    ensure_ros_isolation(env)
    env.setdefault("PYTHONUNBUFFERED", "1")
    # numpy's OpenBLAS threads only add spinning on a small machine (our matrices are one row or one
    # batch); torch's threads are set by train.torch_threads.
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = root + (":" + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    stack = Stack(settings, run_dir, args.resume, args.record, role, run_id, host)
    supervisor = Supervisor(stack.specs(), run_dir / "logs", env, settings.max_respawns, run_dir / "supervisor.json")
    from pher_learner_node.stack.monitor import run_monitor

    config = settings.learner_config
    print(
        f"run_stack: {config.train.env_id} {config.replay.mode.value} seed {config.train.seed}, "
        f"{config.train.epochs} epochs, {len(stack.sim_ids)} training sim(s) + {len(stack.eval_sim_ids)} eval sim(s); "
        f"role {role.value}{f' run {run_id} host {host}' if run_id else ''}, discovery {args.discovery}; "
        f"run folder {run_dir}",
        file=sys.stderr,
    )
    from pher_msgs_py.shm import clean_zombies, snapshot

    shm_before = snapshot()
    outcome = run_monitor(supervisor, settings, variables, show_progress=not args.no_progress)
    # every child has exited and our own ROS context is shut down: what no one holds or maps is a leftover
    shm = clean_zombies(keep=shm_before, min_age_s=0.0, ignore_own_process=True)
    summary = {**outcome, "run_dir": str(run_dir), "respawns": {n: s.respawns for n, s in supervisor.children.items()}}
    summary["shm_cleaned"] = {"segments": shm.zombie_segments, "ports": shm.zombie_ports, "files": len(shm.removed)}
    (run_dir / SUMMARY_NAME).write_text(json.dumps(summary, indent=2, default=str))
    if not args.no_plot and (run_dir / PROGRESS_NAME).is_file():
        try:
            from pher_learner_node.plotting import plot_success

            plot_success([run_dir / PROGRESS_NAME], run_dir / SUCCESS_PLOT_NAME,
                         f"{config.train.env_id} {config.replay.mode.value} seed {config.train.seed} (ROS stack)")  # fmt: skip
        except (ValueError, OSError) as error:
            print(f"run_stack: no plot: {error}", file=sys.stderr)
    success = outcome.get("test_success")
    failed = outcome.get("failed")
    reason = f"{outcome['reason']} ({failed['child']}: {failed['error']})" if failed else outcome["reason"]
    print(
        f"run_stack: {reason}: epoch {outcome.get('epoch')} env_steps {outcome.get('env_steps')} "
        f"test_success {success if success is None or math.isnan(success) else round(success, 3)} "
        f"wall_s {outcome.get('wall_s', 0):.1f}; see {run_dir}",
        file=sys.stderr,
    )
    return 0 if outcome["reason"] in ("finished", "interrupted") else 1
