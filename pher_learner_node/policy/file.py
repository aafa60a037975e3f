"""Policy files: what a standalone policy node or an evaluation runs, without a learner.

Two kinds of file map ``(observation, desired_goal) → action`` exactly as the training policy node's
EVAL mode does, ``a = π(clip((o - μ_o)/σ_o, -c, c), clip((g - μ_g)/σ_g, -c, c))``:

- an **ONNX file** written by ``pher-export`` (:mod:`pher_learner_node.policy.export`), run with
  onnxruntime. Inputs ``observation`` ``[B, obs]`` and ``desired_goal`` ``[B, goal]`` in float64 (the
  contract's type; normalized in float64 like the numpy path, then cast to float32), output ``action``
  ``[B, action]`` float32 in [-1, 1]. Next to it, ``<name>.json`` (the *sidecar*, :class:`PolicyInfo`):
  env id and the module that registers it (``train.env_module``), contract version, segment sizes, action
  names and bounds, normalizer clip, network (``layer_norm`` included), the training run it came from, and the
  ONNX file's SHA-256 (checked on load). A sidecar written before ``env_module`` and ``layer_norm`` were
  recorded loads with ``""`` and ``False``, the values such runs had;
- a **checkpoint** (``checkpoint.pt`` of train_local or the learner node), read with
  ``torch.load(weights_only=True)`` and run in numpy (:class:`~pher_learner_node.policy.numpy_actor.NumpyActor`).
  :func:`policy_from_checkpoint` is the one checkpoint → actor loader: export, evaluate, render and the
  standalone policy node all read checkpoints through it.

Nothing is ever unpickled. :meth:`PolicyInfo.check_spec` compares a file with a sim's spec (env id,
contract version, sizes, action bounds) and raises :class:`PolicyFileError` naming the first mismatch.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from pher_msgs_py import EnvSpec
from pher_msgs_py.topics import CONTRACT_VERSION

if TYPE_CHECKING:
    from pher_learner_node.agent.policy import ActorPolicy
    from pher_learner_node.config import LearnerConfig

FloatArray = npt.NDArray[np.float64]
ActorFunction = Callable[[FloatArray, FloatArray], npt.NDArray[np.float32]]
"""``actor(observation[B, obs], desired_goal[B, goal]) → action[B, action]`` (float32, deterministic)."""
SIDECAR_FORMAT = "pher_policy"
SIDECAR_VERSION = 1
INPUT_NAMES = ("observation", "desired_goal")
OUTPUT_NAME = "action"
OPTIONAL_FIELDS = ("source", "onnx_sha256", "action_names", "env_module", "layer_norm")
"""Sidecar fields that may be absent (older sidecars): they load with their defaults."""


class PolicyFileError(ValueError):
    """A policy file is missing, unreadable, of another format, or does not match a sim's spec."""


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def sidecar_path(onnx_path: Path) -> Path:
    """``policy.onnx`` → ``policy.json``."""
    return onnx_path.with_suffix(".json")


@dataclass(frozen=True)
class PolicyInfo:
    """What a policy file serves (the sidecar of an ONNX file; derived from a checkpoint's config)."""

    env_id: str
    observation_size: int
    goal_size: int
    action_size: int
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    observation_clip: float
    hidden_layers: int
    hidden_size: int
    contract_version: int = CONTRACT_VERSION
    action_names: tuple[str, ...] = ()
    source: Mapping[str, Any] = field(default_factory=dict)
    """The training run: checkpoint path and SHA-256, replay mode, seed, epoch, env steps."""
    onnx_sha256: str = ""
    env_module: str = ""
    """The module imported before the env is made (the training run's ``train.env_module``; ``""``: none)."""
    layer_norm: bool = False
    """The training run's ``network.layer_norm`` (a LayerNorm after each hidden linear layer)."""

    def __post_init__(self) -> None:
        for name in ("observation_size", "goal_size", "action_size", "hidden_layers", "hidden_size"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise PolicyFileError(f"policy {name} must be a positive int, got {value!r}")
        if len(self.action_low) != self.action_size or len(self.action_high) != self.action_size:
            raise PolicyFileError(f"policy action bounds must have {self.action_size} values each")
        if not (np.isfinite(self.observation_clip) and self.observation_clip > 0):
            raise PolicyFileError(f"policy observation_clip must be > 0, got {self.observation_clip}")
        if not isinstance(self.env_module, str):
            raise PolicyFileError(f"policy env_module must be a str, got {self.env_module!r}")
        if not isinstance(self.layer_norm, bool):
            raise PolicyFileError(f"policy layer_norm must be a bool, got {self.layer_norm!r}")

    @property
    def env_ref(self) -> str:
        """``MODULE:ID`` (or the bare id without a module), the form every env-id option takes."""
        return f"{self.env_module}:{self.env_id}" if self.env_module else self.env_id

    def check_spec(self, spec: EnvSpec) -> None:
        """Raise :class:`PolicyFileError` naming the first difference between this policy and ``spec``."""
        checks: list[tuple[str, object, object]] = [
            ("contract_version", self.contract_version, spec.contract_version),
            ("env_id", self.env_id, spec.env_id),
            ("observation_size", self.observation_size, spec.observation_size),
            ("goal_size", self.goal_size, spec.goal_size),
            ("action_size", self.action_size, spec.action_size),
            ("action_low", tuple(self.action_low), tuple(spec.action_low)),
            ("action_high", tuple(self.action_high), tuple(spec.action_high)),
        ]
        for name, mine, theirs in checks:
            if mine != theirs:
                raise PolicyFileError(f"policy {name} is {mine!r} but sim {spec.sim_id} has {theirs!r}")

    # -- sidecar -----------------------------------------------------------------------------------
    def to_json(self) -> str:
        document = {"format": SIDECAR_FORMAT, "format_version": SIDECAR_VERSION, **asdict(self)}
        document["source"] = dict(self.source)
        return json.dumps(document, indent=2, sort_keys=True, allow_nan=False)

    @classmethod
    def from_json(cls, text: str, where: str) -> PolicyInfo:
        try:
            document = json.loads(text)
        except json.JSONDecodeError as error:
            raise PolicyFileError(f"{where}: not JSON: {error}") from None
        if not isinstance(document, dict) or document.get("format") != SIDECAR_FORMAT:
            raise PolicyFileError(f"{where}: not a {SIDECAR_FORMAT} sidecar (format {document.get('format')!r})"
                                  if isinstance(document, dict) else f"{where}: must be a JSON object")  # fmt: skip
        if document.get("format_version") != SIDECAR_VERSION:
            raise PolicyFileError(
                f"{where}: sidecar format_version {document.get('format_version')!r}, this code reads {SIDECAR_VERSION}"
            )
        names = {f for f in cls.__dataclass_fields__}
        values = {k: v for k, v in document.items() if k not in ("format", "format_version")}
        missing = sorted(n for n in names if n not in values and n not in OPTIONAL_FIELDS)
        unknown = sorted(set(values) - names)
        if missing or unknown:
            raise PolicyFileError(f"{where}: missing fields {missing}, unknown fields {unknown}")
        for name in ("action_low", "action_high", "action_names"):
            if name in values:
                values[name] = tuple(values[name])
        try:
            return cls(**values)
        except TypeError as error:
            raise PolicyFileError(f"{where}: {error}") from None

    def write_sidecar(self, path: Path) -> None:
        """Atomic write (temporary file, then rename)."""
        temporary = path.with_name(f".{path.name}.tmp-{os.getpid()}")
        temporary.write_text(self.to_json() + "\n")
        os.replace(temporary, path)


@dataclass(frozen=True)
class LoadedPolicy:
    """A policy file ready to act."""

    path: Path
    info: PolicyInfo
    actor: ActorFunction
    sha256: str
    kind: str
    """``onnx`` or ``checkpoint``."""
    config: LearnerConfig | None = None
    """The training run's config (a checkpoint's; ``None`` for an ONNX file)."""

    @property
    def epoch(self) -> int:
        """Epochs the training run had finished when the file was written (from :attr:`PolicyInfo.source`)."""
        return int(self.info.source.get("epoch", 0))


class OnnxActor:
    """An exported policy run by onnxruntime (one intra-op thread: one row per step in the lockstep)."""

    def __init__(self, path: Path, info: PolicyInfo, threads: int = 1) -> None:
        try:
            import onnxruntime
        except ImportError:
            raise PolicyFileError(
                "running an ONNX policy needs onnxruntime: pip install 'pher-stack[export]'"
            ) from None
        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        try:
            self.session = onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        except Exception as error:  # onnxruntime raises its own exception types for bad files
            raise PolicyFileError(f"{path}: onnxruntime cannot load it: {error}") from None
        inputs = {i.name: i.shape for i in self.session.get_inputs()}
        if set(inputs) != set(INPUT_NAMES) or [o.name for o in self.session.get_outputs()] != [OUTPUT_NAME]:
            raise PolicyFileError(f"{path}: inputs {sorted(inputs)} / outputs, expected {list(INPUT_NAMES)} → action")
        for name, size in (("observation", info.observation_size), ("desired_goal", info.goal_size)):
            if inputs[name][-1] != size:
                raise PolicyFileError(f"{path}: input {name} has width {inputs[name][-1]}, the sidecar says {size}")

    def __call__(self, observation: FloatArray, goal: FloatArray) -> npt.NDArray[np.float32]:
        feeds = {
            "observation": np.ascontiguousarray(observation, dtype=np.float64),
            "desired_goal": np.ascontiguousarray(goal, dtype=np.float64),
        }
        action: npt.NDArray[np.float32] = self.session.run([OUTPUT_NAME], feeds)[0]
        return action


def load_policy_file(path: str | Path) -> LoadedPolicy:
    """An ONNX file (with its sidecar) or a checkpoint; :class:`PolicyFileError` on any problem."""
    source = Path(path)
    if not source.is_file():
        raise PolicyFileError(f"no policy file at {source}")
    if source.suffix == ".onnx":
        sidecar = sidecar_path(source)
        if not sidecar.is_file():
            raise PolicyFileError(f"{source}: its sidecar {sidecar} is missing (pher-export writes both)")
        info = PolicyInfo.from_json(sidecar.read_text(), str(sidecar))
        digest = sha256_of(source)
        if info.onnx_sha256 and info.onnx_sha256 != digest:
            raise PolicyFileError(
                f"{source}: SHA-256 {digest[:12]}… differs from its sidecar's {info.onnx_sha256[:12]}…"
            )
        return LoadedPolicy(source, info, OnnxActor(source, info), digest, "onnx")
    from pher_learner_node.policy.numpy_actor import NumpyActor

    policy, info, config = policy_from_checkpoint(source)
    return LoadedPolicy(source, info, NumpyActor.from_policy(policy), sha256_of(source), "checkpoint", config)


def policy_from_checkpoint(path: Path) -> tuple[ActorPolicy, PolicyInfo, LearnerConfig]:
    """The actor (with its normalizer statistics), its :class:`PolicyInfo` and the training config of a
    train_local or learner-node checkpoint, read with ``torch.load(weights_only=True)``.

    The sizes come from the checkpoint's own tensors (no env is built). The config is read with
    :func:`~pher_learner_node.params.unflatten_recorded`, so a checkpoint written before a config field existed
    loads with the value such runs had. Any problem is a :class:`PolicyFileError` of one line.
    """
    from pher_learner_node.agent.actor_tensors import actor_layer_names
    from pher_learner_node.agent.policy import ActorPolicy
    from pher_learner_node.checkpoint import CheckpointError, load_checkpoint
    from pher_learner_node.config import ConfigError, LearnerConfig
    from pher_learner_node.episode import EpisodeDims
    from pher_learner_node.params import ParameterError, unflatten_recorded

    try:
        payload = load_checkpoint(path)
        config = unflatten_recorded(LearnerConfig, payload["config"])
        agent = payload["core"]["agent"]
        actor_state: Mapping[str, Any] = agent["actor"]
        statistics = {
            f"{name}.{key}": np.asarray(agent[name][key], dtype=np.float64)
            for name in ("observation_normalizer", "goal_normalizer")
            for key in ("mean", "std")
        }
    except CheckpointError as error:
        text = str(error).splitlines()[0]
        if "Weights only load failed" in text:  # torch's multi-line explanation: it holds more than tensors
            text = (
                text[: text.index("Weights only load failed")] + "it holds objects other than tensors (never unpickled)"
            )
        raise PolicyFileError(text) from None
    except (KeyError, TypeError, AttributeError, ConfigError, ParameterError) as error:
        raise PolicyFileError(f"{path}: not a training checkpoint of this stack ({error!r})") from None
    output_layer = actor_layer_names(config.network.hidden_layers, config.network.layer_norm)[-1].removeprefix("actor.")
    dims = EpisodeDims(
        statistics["observation_normalizer.mean"].shape[0],
        statistics["goal_normalizer.mean"].shape[0],
        int(actor_state[f"{output_layer}.weight"].shape[0]),
    )
    policy = ActorPolicy(config.network, dims, config.exploration, config.ddpg.observation_clip)
    tensors = {f"actor.{k}": v.detach().numpy().astype(np.float32) for k, v in actor_state.items()}
    try:
        policy.load_tensors({**tensors, **statistics})
    except ValueError as error:
        raise PolicyFileError(f"{path}: {error}") from None
    progress = payload.get("trainer") or payload.get("loop") or {}
    info = PolicyInfo(
        env_id=config.train.env_id,
        observation_size=dims.observation,
        goal_size=dims.goal,
        action_size=dims.action,
        action_low=(-1.0,) * dims.action,
        action_high=(1.0,) * dims.action,
        observation_clip=float(config.ddpg.observation_clip),
        hidden_layers=config.network.hidden_layers,
        hidden_size=config.network.hidden_size,
        env_module=config.train.env_module,
        layer_norm=config.network.layer_norm,
        source={
            "checkpoint": str(path.resolve()),
            "checkpoint_sha256": sha256_of(path),
            "replay_mode": config.replay.mode.value,
            "seed": config.train.seed,
            "epoch": int(progress.get("epoch", 0)),
            "env_steps": int(progress.get("env_steps", 0)),
        },
    )
    return policy, info, config
