"""Mirror config dataclasses 1:1 onto flat ROS parameters and CLI arguments (no rclpy here).

Flat names are the dotted path of each scalar field: ``LearnerConfig().replay.alpha`` is
``"replay.alpha"``. Enums travel as their string value, everything else as int/float/bool/str,
which are exactly the ROS parameter types, so a node does::

    for name, value in flatten(LearnerConfig()).items():
        node.declare_parameter(name, value)
    config = unflatten(LearnerConfig, {n: node.get_parameter(n).value for n in names})

CLI: every field is ``--<section>.<field>`` (e.g. ``--replay.alpha 0.5``), plus short aliases
given by the caller (train_local: ``--env --replay --seed --epochs``...). Only the options given on
the command line override the base config.
"""

from __future__ import annotations

import argparse
import dataclasses
import enum
import itertools
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

from pher_learner_node.config import RECORDED_BEFORE_FIELD

Scalar = bool | int | float | str
T = TypeVar("T")


class ParameterError(ValueError):
    """A flat parameter is unknown or has the wrong type; the message names it."""


def _field_types(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _is_config(tp: object) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def flatten(config: object, prefix: str = "") -> dict[str, Scalar]:
    """``{"replay.alpha": 0.6, "replay.mode": "pher", ...}`` for a (nested) config dataclass."""
    if not dataclasses.is_dataclass(config) or isinstance(config, type):
        raise TypeError(f"flatten expects a dataclass instance, got {type(config).__name__}")
    flat: dict[str, Scalar] = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        name = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            flat.update(flatten(value, prefix=f"{name}."))
        elif isinstance(value, enum.Enum):
            flat[name] = value.value
        elif isinstance(value, bool | int | float | str):
            flat[name] = value
        else:
            raise TypeError(f"{name}: unsupported field type {type(value).__name__}")
    return flat


def _convert(name: str, tp: Any, value: object) -> object:
    """Check/convert one flat value to the field's type; ParameterError if impossible."""
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        if isinstance(value, tp):
            return value
        try:
            return tp(value)
        except ValueError:
            choices = ", ".join(str(m.value) for m in tp)
            raise ParameterError(f"{name}: {value!r} is not one of {choices}") from None
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ParameterError(f"{name}: expected bool, got {type(value).__name__} {value!r}")
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ParameterError(f"{name}: expected int, got {type(value).__name__} {value!r}")
    if tp is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        raise ParameterError(f"{name}: expected float, got {type(value).__name__} {value!r}")
    if tp is str:
        if isinstance(value, str):
            return value
        raise ParameterError(f"{name}: expected str, got {type(value).__name__} {value!r}")
    raise ParameterError(f"{name}: unsupported field type {tp!r}")


def unflatten(cls: type[T], flat: Mapping[str, object], base: T | None = None) -> T:
    """Build ``cls`` from flat values, starting from ``base`` (default: ``cls()``).

    Keys that name no field raise ParameterError; so do values of the wrong type. Range errors
    come from the dataclasses' own validation (ConfigError).
    """
    start = base if base is not None else cls()
    known = flatten(start)
    unknown = sorted(set(flat) - set(known))
    if unknown:
        raise ParameterError(f"unknown parameter(s) {unknown}; known: {sorted(known)}")
    return _rebuild(cls, start, flat, prefix="")


def unflatten_recorded(cls: type[T], flat: Mapping[str, object]) -> T:
    """:func:`unflatten` for a *recorded* flat config (checkpoint, config.yaml, stack settings).

    A field the record predates takes the value those runs had (``RECORDED_BEFORE_FIELD`` of the
    config module, e.g. ``ddpg.matmul_precision = fp32``), not today's default, so a resumed or
    reused run keeps the arithmetic it was trained with.
    """
    known = flatten(cls())
    history = {name: value for name, value in RECORDED_BEFORE_FIELD.items() if name in known and name not in flat}
    return unflatten(cls, {**history, **flat})


def _rebuild(cls: type[T], current: T, flat: Mapping[str, object], prefix: str) -> T:
    types = _field_types(cls)
    changes: dict[str, object] = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        name = f"{prefix}{f.name}"
        tp = types[f.name]
        if _is_config(tp):
            changes[f.name] = _rebuild(tp, getattr(current, f.name), flat, prefix=f"{name}.")
        elif name in flat:
            changes[f.name] = _convert(name, tp, flat[name])
    return dataclasses.replace(current, **changes)  # type: ignore[type-var]


def field_docs(cls: type, prefix: str = "") -> dict[str, str]:
    """Flat name → the field's docstring (the string literal under the field), for help texts."""
    import ast
    import inspect
    import textwrap

    docs: dict[str, str] = {}
    types = _field_types(cls)
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError):
        tree = None
    own: dict[str, str] = {}
    if tree is not None:
        body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
        for previous, node in itertools.pairwise(body):
            if (
                isinstance(previous, ast.AnnAssign)
                and isinstance(previous.target, ast.Name)
                and isinstance(node, ast.Expr)
                and isinstance(node.value, ast.Constant)
                and isinstance(node.value.value, str)
            ):
                own[previous.target.id] = " ".join(node.value.value.split())
    for f in dataclasses.fields(cls):
        name = f"{prefix}{f.name}"
        if _is_config(types[f.name]):
            docs.update(field_docs(types[f.name], prefix=f"{name}."))
        else:
            docs[name] = own.get(f.name, "")
    return docs


def _parse_bool(text: str) -> bool:
    lowered = text.strip().lower()
    if lowered in ("1", "true", "yes", "on"):
        return True
    if lowered in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true/false, got {text!r}")


def add_arguments(
    parser: argparse.ArgumentParser,
    cls: type,
    aliases: Mapping[str, str] | None = None,
) -> None:
    """Add ``--<flat.name>`` for every field of ``cls`` (and ``aliases``: option → flat name).

    Defaults are suppressed, so the namespace holds only what the user gave; see
    :func:`overrides_from_args`. Help shows the field docstring and the default.
    """
    aliases = dict(aliases or {})
    defaults = flatten(cls())
    docs = field_docs(cls)
    types = _flat_types(cls)
    by_name: dict[str, list[str]] = {name: [f"--{name}"] for name in defaults}
    for option, name in aliases.items():
        if name not in defaults:
            raise ParameterError(f"alias {option!r} points to unknown parameter {name!r}")
        by_name[name].insert(0, option)
    group = parser.add_argument_group(f"{cls.__name__} parameters")
    for name, default in defaults.items():
        tp = types[name]
        kwargs: dict[str, Any] = {
            "dest": name,
            "default": argparse.SUPPRESS,
            "help": f"{docs.get(name, '')} (default: {default})",
        }
        if isinstance(tp, type) and issubclass(tp, enum.Enum):
            kwargs["choices"] = [m.value for m in tp]
        elif tp is bool:
            kwargs["type"] = _parse_bool
            kwargs["metavar"] = "BOOL"
        else:
            kwargs["type"] = tp
        group.add_argument(*by_name[name], **kwargs)


def _flat_types(cls: type, prefix: str = "") -> dict[str, Any]:
    result: dict[str, Any] = {}
    types = _field_types(cls)
    for f in dataclasses.fields(cls):
        tp = types[f.name]
        if _is_config(tp):
            result.update(_flat_types(tp, prefix=f"{prefix}{f.name}."))
        else:
            result[f"{prefix}{f.name}"] = tp
    return result


def overrides_from_args(namespace: argparse.Namespace, cls: type) -> dict[str, object]:
    """The flat values the user actually gave on the command line."""
    names = set(flatten(cls()))
    return {k: v for k, v in vars(namespace).items() if k in names}
