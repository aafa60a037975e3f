"""Versioned, atomic checkpoints that never unpickle arbitrary objects.

File = ``torch.save({"schema": SCHEMA, "version": VERSION, "payload": ...})``, written to a
temporary file in the same folder, fsync'ed, then ``os.replace``d over the target, so a crash
leaves either the old or the new checkpoint. Loading uses ``torch.load(weights_only=True)``,
which only rebuilds tensors and plain containers/scalars. numpy arrays are stored as
``{"__ndarray__": tensor}`` and turned back into numpy arrays on load.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

SCHEMA = "pher_learner_checkpoint"
VERSION = 1
_NDARRAY = "__ndarray__"


class CheckpointError(RuntimeError):
    """A checkpoint is missing, unreadable, corrupted or of another schema version."""


def _encode(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return {_NDARRAY: torch.from_numpy(np.ascontiguousarray(value).copy())}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return {key: _encode(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        encoded = [_encode(item) for item in value]
        return encoded if isinstance(value, list) else tuple(encoded)
    return value


def _decode(value: Any) -> Any:
    if isinstance(value, dict):
        if set(value) == {_NDARRAY} and isinstance(value[_NDARRAY], torch.Tensor):
            return value[_NDARRAY].numpy()
        return {key: _decode(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_decode(item) for item in value]
    if isinstance(value, tuple):
        return tuple(_decode(item) for item in value)
    return value


def _reason(error: Exception) -> str:
    """One line of why ``torch.load`` failed. A weights-only load wraps the unpickler's own reason in a long
    paragraph that advises ``weights_only=False``, which a checkpoint reader must never take; keep the reason."""
    text = str(error)
    marker = "WeightsUnpickler error:"
    if marker in text:
        text = text.split(marker, 1)[1].split("Check the documentation", 1)[0]
    return f"{type(error).__name__}: {' '.join(text.split())}"


def save_checkpoint(path: str | Path, payload: Mapping[str, Any]) -> None:
    """Atomically write ``payload`` (tensors, numpy arrays, plain containers and scalars)."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    temporary = target.with_name(f".{target.name}.tmp-{os.getpid()}")
    document = {"schema": SCHEMA, "version": VERSION, "payload": _encode(payload)}
    try:
        with open(temporary, "wb") as handle:
            torch.save(document, handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, target)
    finally:
        if temporary.exists():
            temporary.unlink()


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """The payload of a checkpoint; CheckpointError if missing, corrupted or of another version."""
    source = Path(path)
    if not source.is_file():
        raise CheckpointError(f"no checkpoint file at {source}")
    try:
        document = torch.load(source, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises many types for bad files
        raise CheckpointError(f"checkpoint {source} is corrupted or not a torch file ({_reason(error)})") from error
    if not isinstance(document, dict) or document.get("schema") != SCHEMA:
        schema = document.get("schema") if isinstance(document, dict) else type(document).__name__
        raise CheckpointError(f"checkpoint {source} has schema {schema!r}, expected {SCHEMA!r}")
    if document.get("version") != VERSION:
        raise CheckpointError(
            f"checkpoint {source} has schema version {document.get('version')!r}, this code reads {VERSION}"
        )
    payload = document.get("payload")
    if not isinstance(payload, dict):
        raise CheckpointError(f"checkpoint {source} has no payload dict")
    return dict(_decode(payload))
