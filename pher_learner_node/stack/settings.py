"""run_stack's configuration: ROS params files (``config/*.yaml``) + CLI → one resolved run config.

Files (ROS 2 params-file syntax, so each can also be passed to a node with ``--params-file``):

- ``config/stack.yaml``: ``/**`` holds the shared LearnerConfig (learner and policy read the same
  ``network.*``, ``exploration.*``…), ``pher_learner`` the learner node's own parameters, ``run_stack``
  the launcher's (``num_sims``, ``envs_per_process``, ``max_respawns``, ``eval_sims``, ``sim.*`` parameters
  passed to every sim).
- ``config/policy.yaml``: ``pher_policy``, the policy node's own parameters.
- ``config/env/<env_id>.yaml`` (optional): an overlay for one task (e.g. the FetchReach quick demo);
  applied when ``--env`` selects that task.

Precedence, lowest first: the dataclass defaults, stack.yaml + policy.yaml, the env overlay, the CLI.
The resolved parameters are written to the run folder as ``params.yaml`` (what the nodes get) and
``run_config.json`` (everything, including the launcher's settings), which ``--resume`` reads back.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from pher_learner_node.config import LearnerConfig
from pher_learner_node.params import flatten, unflatten, unflatten_recorded
from pher_msgs_py.topics import LEARNER_NODE_NAME

WILDCARD = "/**"
LEARNER_NODE = LEARNER_NODE_NAME
POLICY_NODE = "pher_policy"
STACK_NODE = "run_stack"
PARAMS = "ros__parameters"
REPO_ROOT = Path(__file__).resolve().parents[2]
CONFIG_DIR = REPO_ROOT / "config"


class SettingsError(ValueError):
    """A config file or CLI value is wrong; the message names the file or option."""


def flatten_tree(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"replay": {"mode": "pher"}}`` → ``{"replay.mode": "pher"}`` (ROS's own nesting rule)."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten_tree(value, f"{name}."))
        else:
            flat[name] = value
    return flat


def read_params_file(path: Path) -> dict[str, dict[str, Any]]:
    """Node name → flat parameters of a ROS params file."""
    try:
        document = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as error:
        raise SettingsError(f"{path}: cannot read: {error}") from None
    if not isinstance(document, dict):
        raise SettingsError(f"{path}: must map node names to {{{PARAMS}: ...}}")
    nodes: dict[str, dict[str, Any]] = {}
    for node, body in document.items():
        if not isinstance(body, dict) or set(body) != {PARAMS} or not isinstance(body[PARAMS], dict):
            raise SettingsError(f"{path}: entry {node!r} must be {{{PARAMS}: {{...}}}}")
        nodes[str(node)] = flatten_tree(body[PARAMS])
    return nodes


@dataclass
class StackSettings:
    """Everything a run needs, resolved."""

    learner_config: LearnerConfig
    learner_params: dict[str, Any] = field(default_factory=dict)
    policy_params: dict[str, Any] = field(default_factory=dict)
    stack_params: dict[str, Any] = field(default_factory=dict)
    sources: list[str] = field(default_factory=list)

    @property
    def num_sims(self) -> int:
        return int(self.stack_params.get("num_sims", 2))

    @property
    def envs_per_process(self) -> int:
        """Training sims stepped by one sim process (one step batch and one command batch per round); 1:
        a process per sim, each on its own topics."""
        return int(self.stack_params.get("envs_per_process", 1))

    @property
    def eval_sims(self) -> int:
        return int(self.stack_params.get("eval_sims", 1))

    @property
    def max_respawns(self) -> int:
        return int(self.stack_params.get("max_respawns", 3))

    @property
    def sim_params(self) -> dict[str, Any]:
        return {k[len("sim.") :]: v for k, v in self.stack_params.items() if k.startswith("sim.")}

    def params_document(self) -> dict[str, Any]:
        """The ROS params file the learner and policy nodes get."""
        return {
            WILDCARD: {PARAMS: flatten(self.learner_config)},
            LEARNER_NODE: {PARAMS: dict(self.learner_params)},
            POLICY_NODE: {PARAMS: dict(self.policy_params)},
        }

    def to_json(self) -> dict[str, Any]:
        return {
            "learner_config": flatten(self.learner_config),
            "learner_params": self.learner_params,
            "policy_params": self.policy_params,
            "stack_params": self.stack_params,
            "sources": self.sources,
        }

    @classmethod
    def from_json(cls, document: Mapping[str, Any]) -> StackSettings:
        return cls(
            unflatten_recorded(LearnerConfig, document["learner_config"]),
            dict(document["learner_params"]),
            dict(document["policy_params"]),
            dict(document["stack_params"]),
            list(document.get("sources", [])),
        )

    def write(self, run_dir: Path) -> Path:
        params = run_dir / "params.yaml"
        params.write_text(yaml.safe_dump(self.params_document(), sort_keys=False))
        (run_dir / "run_config.json").write_text(json.dumps(self.to_json(), indent=2))
        return params


def overlay_path(config_dir: Path, env_id: str) -> Path:
    """``<config_dir>/env/<ID>.yaml``, the task overlay of env ``ID`` (a ``MODULE:`` prefix is left out)."""
    return config_dir / "env" / f"{env_id.rpartition(':')[2]}.yaml"


def resolve(
    env_id: str | None,
    learner_overrides: Mapping[str, object],
    stack_overrides: Mapping[str, object],
    config_dir: Path = CONFIG_DIR,
    min_sims: int = 1,
) -> StackSettings:
    """Defaults < config files < env overlay < CLI; see the module docstring. ``min_sims``: 0 for a learner host."""
    shared: dict[str, Any] = {}
    per_node: dict[str, dict[str, Any]] = {LEARNER_NODE: {}, POLICY_NODE: {}, STACK_NODE: {}}
    sources: list[str] = []
    files = [config_dir / "stack.yaml", config_dir / "policy.yaml"]
    base_env = env_id
    if base_env is None:
        for path in files:
            if path.is_file():
                base_env = read_params_file(path).get(WILDCARD, {}).get("train.env_id", base_env)
    if base_env is not None:
        files.append(overlay_path(config_dir, str(base_env)))
    for path in files:
        if not path.is_file():
            continue
        sources.append(str(path))
        for node, params in read_params_file(path).items():
            if node == WILDCARD:
                shared.update(params)
            elif node in per_node:
                per_node[node].update(params)
            else:
                raise SettingsError(f"{path}: unknown node entry {node!r} (use {WILDCARD}, {sorted(per_node)})")
    shared.update(learner_overrides)
    if env_id is not None:
        shared["train.env_id"] = env_id
    try:
        config = unflatten(LearnerConfig, shared)
    except ValueError as error:
        raise SettingsError(f"learner config: {error}") from None
    stack = copy.deepcopy(per_node[STACK_NODE])
    stack.update({k: v for k, v in stack_overrides.items() if v is not None})
    settings = StackSettings(config, per_node[LEARNER_NODE], per_node[POLICY_NODE], stack, sources)
    if settings.num_sims < min_sims or settings.eval_sims < 0 or settings.max_respawns < 0:
        raise SettingsError(
            f"num_sims must be >= {min_sims}, eval_sims and max_respawns >= 0; got {settings.num_sims}, "
            f"{settings.eval_sims}, {settings.max_respawns}"
        )
    if settings.envs_per_process < 1:
        raise SettingsError(f"envs_per_process must be >= 1, got {settings.envs_per_process}")
    return settings
