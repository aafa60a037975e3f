"""Actor weights and normalizer statistics, learner → policy, without pickle.

Wire format: ``std_msgs/UInt8MultiArray`` with exactly two labelled segments,

    layout.dim[0] = {label: "manifest", size: M, stride: 0}
    layout.dim[1] = {label: "payload",  size: P, stride: M}
    data          = manifest (M bytes of UTF-8 JSON) + payload (P bytes)

The manifest is a JSON object:

    {"format": "pher_weights", "contract_version": 1, "version": <int, increasing>,
     "payload_bytes": P, "payload_crc32": <zlib.crc32 of the payload>,
     "metadata": {<str>: <str | int | float>},
     "tensors": [{"name": str, "dtype": "float32" | "float64", "shape": [int, ...],
                  "offset": int, "nbytes": int}, ...]}

Each tensor is its little-endian C-order bytes at ``offset`` in the payload, tensors packed in manifest
order with no gaps. Decoding checks every field, the sizes, the CRC and finiteness, so a truncated or
corrupted payload raises :class:`ContractError` and is never loaded.

Signed (authenticated) weights carry a third segment,

    layout.dim[2] = {label: "hmac_sha256", size: 32, stride: M + P}

the HMAC-SHA256 of the run id, the payload's order ``(incarnation_ns, version)``, manifest and payload under the
stack's shared key (:mod:`pher_msgs_py.stack_key`). ``from_msg(message, key, run_id)`` with a key rejects an
unsigned, wrongly signed or other run's
message (:attr:`Violation.SIGNATURE`) before it checks anything but the layout and the manifest's JSON (which
states the order the tag is bound to; a manifest that does not parse cannot verify, and is a SIGNATURE
violation too); without a key the tag is not checked.

Order. A signature proves who made a payload, not that it is the newest: a recorded payload of the same
learner is validly signed forever. So every payload is ordered by :attr:`WeightsPayload.order`,
``(incarnation_ns, version)`` compared lexicographically. ``version`` counts the payloads of one learner
process; ``metadata["incarnation_ns"]`` (:data:`INCARNATION_KEY`) is that process's start, wall-clock
nanoseconds, so a respawned learner, which resumes ``version`` from an older checkpoint (possibly below what
its predecessor published), still orders after every payload of its predecessor. A payload without the
key orders as incarnation 0 (before any learner that sets it). The signature binds the order, and a consumer that has loaded order ``o`` loads only payloads of order ``> o``: an older
payload, or the loaded one recorded and published again, is refused.
"""

from __future__ import annotations

import json
import math
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from pher_msgs_py.errors import ContractError, Violation
from pher_msgs_py.labelled import Dimension, LabelledArray, Layout, MultiArray
from pher_msgs_py.stack_key import TAG_BYTES, TAG_LABEL, tag_matches, weights_tag
from pher_msgs_py.topics import CONTRACT_VERSION

RECORD = "Weights"
FORMAT = "pher_weights"
DTYPES: dict[str, np.dtype[Any]] = {"float32": np.dtype("<f4"), "float64": np.dtype("<f8")}
MetadataValue = str | int | float


@dataclass(frozen=True)
class TensorEntry:
    """One tensor's place in the payload."""

    name: str
    dtype: str
    shape: tuple[int, ...]
    offset: int
    nbytes: int


@dataclass(frozen=True)
class WeightsManifest:
    """What the payload holds; the policy checks it against its own network before loading."""

    version: int
    tensors: tuple[TensorEntry, ...]
    payload_bytes: int
    payload_crc32: int
    metadata: Mapping[str, MetadataValue] = field(default_factory=dict)
    contract_version: int = CONTRACT_VERSION

    def shapes(self) -> dict[str, tuple[int, ...]]:
        return {t.name: t.shape for t in self.tensors}

    def to_json(self) -> str:
        return json.dumps(
            {
                "format": FORMAT,
                "contract_version": self.contract_version,
                "version": self.version,
                "payload_bytes": self.payload_bytes,
                "payload_crc32": self.payload_crc32,
                "metadata": dict(self.metadata),
                "tensors": [
                    {"name": t.name, "dtype": t.dtype, "shape": list(t.shape), "offset": t.offset, "nbytes": t.nbytes}
                    for t in self.tensors
                ],
            },
            allow_nan=False,
            sort_keys=True,
        )

    @classmethod
    def from_json(cls, text: str) -> WeightsManifest:
        try:
            payload = json.loads(text)
        except (json.JSONDecodeError, UnicodeDecodeError) as error:
            raise ContractError(RECORD, "manifest", Violation.BAD_JSON, f"is not JSON: {error}") from None
        if not isinstance(payload, dict):
            raise ContractError(RECORD, "manifest", Violation.BAD_JSON, "must be a JSON object")
        keys = {"format", "contract_version", "version", "payload_bytes", "payload_crc32", "metadata", "tensors"}
        for key in sorted(keys - payload.keys()):
            raise ContractError(RECORD, key, Violation.MISSING_LABEL, "missing from the manifest")
        for key in sorted(payload.keys() - keys):
            raise ContractError(RECORD, key, Violation.EXTRA_LABEL, "unexpected in the manifest")
        if payload["format"] != FORMAT:
            raise ContractError(RECORD, "format", Violation.BAD_TYPE, f"is {payload['format']!r}, expected {FORMAT!r}")
        if payload["contract_version"] != CONTRACT_VERSION:
            raise ContractError(
                RECORD,
                "contract_version",
                Violation.VERSION_MISMATCH,
                f"is {payload['contract_version']!r}, expected {CONTRACT_VERSION}",
            )
        for key in ("version", "payload_bytes", "payload_crc32"):
            if isinstance(payload[key], bool) or not isinstance(payload[key], int) or payload[key] < 0:
                raise ContractError(
                    RECORD, key, Violation.NON_INTEGER, f"must be a non-negative int, got {payload[key]!r}"
                )
        metadata = payload["metadata"]
        if not isinstance(metadata, dict) or not all(
            isinstance(v, str | int | float) and not isinstance(v, bool) for v in metadata.values()
        ):
            raise ContractError(RECORD, "metadata", Violation.BAD_TYPE, "must map names to strings or numbers")
        if not isinstance(payload["tensors"], list):
            raise ContractError(RECORD, "tensors", Violation.BAD_TYPE, "must be a list")
        entries = []
        offset = 0
        for i, raw in enumerate(payload["tensors"]):
            where = f"tensors[{i}]"
            if not isinstance(raw, dict) or set(raw) != {"name", "dtype", "shape", "offset", "nbytes"}:
                raise ContractError(
                    RECORD, where, Violation.BAD_TYPE, "needs exactly name, dtype, shape, offset, nbytes"
                )
            if not isinstance(raw["name"], str) or raw["dtype"] not in DTYPES:
                raise ContractError(
                    RECORD, where, Violation.BAD_TYPE, f"bad name or dtype {raw['dtype']!r} (float32 or float64)"
                )
            shape = raw["shape"]
            if not isinstance(shape, list) or not all(
                isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in shape
            ):
                raise ContractError(
                    RECORD, f"{where}.shape", Violation.BAD_TYPE, f"must be a list of non-negative ints, got {shape!r}"
                )
            nbytes = math.prod(shape) * DTYPES[raw["dtype"]].itemsize
            if raw["offset"] != offset or raw["nbytes"] != nbytes:
                raise ContractError(
                    RECORD,
                    f"{where}.offset",
                    Violation.BAD_LAYOUT,
                    f"{raw['name']}: offset {raw['offset']} / nbytes {raw['nbytes']}, expected {offset} / {nbytes}",
                )
            entries.append(TensorEntry(raw["name"], raw["dtype"], tuple(shape), offset, nbytes))
            offset += nbytes
        if offset != payload["payload_bytes"]:
            raise ContractError(
                RECORD,
                "payload_bytes",
                Violation.WRONG_SIZE,
                f"is {payload['payload_bytes']}, tensors add up to {offset}",
            )
        return cls(
            version=payload["version"],
            tensors=tuple(entries),
            payload_bytes=payload["payload_bytes"],
            payload_crc32=payload["payload_crc32"],
            metadata=metadata,
            contract_version=payload["contract_version"],
        )


INCARNATION_KEY = "incarnation_ns"
"""Metadata key: the publishing learner process's start, ``time.time_ns()`` (see "Order" above)."""


@dataclass(frozen=True, eq=False)
class WeightsPayload:
    """Named tensors (float32 or float64 numpy arrays, in order) plus a version and free metadata."""

    version: int
    tensors: Mapping[str, npt.NDArray[Any]]
    metadata: Mapping[str, MetadataValue] = field(default_factory=dict)

    @property
    def order(self) -> tuple[int, int]:
        """``(incarnation_ns, version)``: a newer payload orders higher (module docstring, "Order")."""
        return order_of(self.version, self.metadata)

    def manifest_and_payload(self) -> tuple[WeightsManifest, bytes]:
        entries = []
        chunks = []
        offset = 0
        for name, tensor in self.tensors.items():
            dtype_name = str(np.asarray(tensor).dtype)
            if dtype_name not in DTYPES:
                raise ContractError(RECORD, name, Violation.BAD_TYPE, f"dtype {dtype_name} is not float32/float64")
            if not np.all(np.isfinite(tensor)):
                raise ContractError(RECORD, name, Violation.NON_FINITE, "contains NaN or inf")
            data = np.ascontiguousarray(tensor, dtype=DTYPES[dtype_name]).tobytes()
            entries.append(TensorEntry(name, dtype_name, tuple(int(s) for s in np.shape(tensor)), offset, len(data)))
            chunks.append(data)
            offset += len(data)
        payload = b"".join(chunks)
        manifest = WeightsManifest(self.version, tuple(entries), len(payload), zlib.crc32(payload), dict(self.metadata))
        return manifest, payload

    def to_labelled(self, key: bytes | None = None, run_id: str = "") -> LabelledArray:
        """The ``UInt8MultiArray`` fields; with ``key``, signed for the run ``run_id`` (a third segment
        ``hmac_sha256``). :func:`pher_msgs_py.ros_messages.to_msg` makes the message."""
        manifest, payload = self.manifest_and_payload()
        header = manifest.to_json().encode("utf-8")
        dims = [Dimension("manifest", len(header), 0), Dimension("payload", len(payload), len(header))]
        data = header + payload
        if key is not None:
            dims.append(Dimension(TAG_LABEL, TAG_BYTES, len(data)))
            data += weights_tag(key, header, payload, run_id, *self.order)
        return LabelledArray(Layout(tuple(dims)), np.frombuffer(data, dtype=np.uint8))

    @classmethod
    def from_msg(cls, message: MultiArray, key: bytes | None = None, run_id: str = "") -> WeightsPayload:
        """Decode and check; with ``key``, only a message whose tag verifies for the run ``run_id`` (else
        ``Violation.SIGNATURE``)."""
        dims = list(message.layout.dim)
        labels = [d.label for d in dims]
        signed = labels == ["manifest", "payload", TAG_LABEL]
        if labels != ["manifest", "payload"] and not signed:
            raise ContractError(
                RECORD,
                "layout.dim",
                Violation.BAD_LAYOUT,
                f"labels are {labels}, expected ['manifest', 'payload'] (+ '{TAG_LABEL}' when signed)",
            )
        if key is not None and not signed:
            raise ContractError(RECORD, TAG_LABEL, Violation.SIGNATURE, "missing: this receiver needs signed weights")
        data = bytes(message.data)
        header_size, payload_size = dims[0].size, dims[1].size
        tag_size = dims[2].size if signed else 0
        if (
            dims[0].stride != 0
            or dims[1].stride != header_size
            or (signed and (dims[2].stride != header_size + payload_size or tag_size != TAG_BYTES))
            or header_size + payload_size + tag_size != len(data)
        ):
            raise ContractError(
                RECORD,
                "layout.dim",
                Violation.WRONG_SIZE,
                f"segments {[d.size for d in dims]} bytes at {[d.stride for d in dims]} do not match {len(data)} data bytes",
            )
        header = data[:header_size]
        try:
            manifest = WeightsManifest.from_json(
                header.decode("utf-8", errors="strict") if _is_utf8(header) else "\x00"
            )
        except ContractError:
            if key is None:
                raise
            raise ContractError(
                RECORD, TAG_LABEL, Violation.SIGNATURE, "does not verify (the manifest is altered)"
            ) from None
        if key is not None:
            end = header_size + payload_size
            order = order_of(manifest.version, manifest.metadata)
            if not tag_matches(key, header, data[header_size:end], run_id, *order, data[end:]):
                raise ContractError(
                    RECORD, TAG_LABEL, Violation.SIGNATURE, "does not verify (wrong key or run id, or altered)"
                )
        data = data[: header_size + payload_size]
        payload = data[header_size:]
        if len(payload) != manifest.payload_bytes:
            raise ContractError(
                RECORD,
                "payload",
                Violation.WRONG_SIZE,
                f"has {len(payload)} bytes, manifest says {manifest.payload_bytes}",
            )
        if zlib.crc32(payload) != manifest.payload_crc32:
            raise ContractError(
                RECORD, "payload", Violation.CHECKSUM, "CRC32 does not match the manifest (corrupted payload)"
            )
        tensors: dict[str, npt.NDArray[Any]] = {}
        for entry in manifest.tensors:
            tensor = np.frombuffer(
                payload, dtype=DTYPES[entry.dtype], count=math.prod(entry.shape), offset=entry.offset
            )
            if not np.all(np.isfinite(tensor)):
                raise ContractError(RECORD, entry.name, Violation.NON_FINITE, "contains NaN or inf")
            tensors[entry.name] = tensor.reshape(entry.shape).astype(entry.dtype)
        return cls(version=manifest.version, tensors=tensors, metadata=dict(manifest.metadata))

    def equals(self, other: WeightsPayload) -> bool:
        return (
            self.version == other.version
            and dict(self.metadata) == dict(other.metadata)
            and list(self.tensors) == list(other.tensors)
            and all(
                self.tensors[n].dtype == other.tensors[n].dtype
                and self.tensors[n].shape == other.tensors[n].shape
                and self.tensors[n].tobytes() == other.tensors[n].tobytes()
                for n in self.tensors
            )
        )


def order_of(version: int, metadata: Mapping[str, MetadataValue]) -> tuple[int, int]:
    """``(incarnation_ns, version)``; an incarnation that is not a non-negative int orders as 0."""
    incarnation = metadata.get(INCARNATION_KEY, 0)
    if isinstance(incarnation, int) and not isinstance(incarnation, bool) and incarnation >= 0:
        return (incarnation, version)
    return (0, version)


def _is_utf8(data: bytes) -> bool:
    try:
        data.decode("utf-8")
    except UnicodeDecodeError:
        return False
    return True
