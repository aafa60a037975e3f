"""The stack's shared key and the HMAC-SHA256 that authenticates the weights on ``/pher/policy/weights``.

The fastrtps wheels are built without DDS security (SROS2 is not available), so with subnet discovery
anyone on the LAN could publish a valid-looking weights payload. The learner therefore signs every
payload with a key shared by the learner and the policy, and the policy loads only payloads whose tag
verifies:

    tag = HMAC-SHA256(key, DOMAIN_TAG ‖ u64_le(len(run_id)) ‖ run_id ‖ u64_le(incarnation_ns) ‖ u64_le(version)
                           ‖ u64_le(len(manifest)) ‖ manifest ‖ payload)

``manifest`` and ``payload`` are the two byte segments of the message (see :mod:`pher_msgs_py.weights`).
``run_id`` (UTF-8) is the stack run's id that signer and verifier are configured with (``run_stack --run-id``
of a multi-host run; ``""`` on a single host), so a payload of another run signed with the same key does not
verify. ``incarnation_ns`` (the learner process's start) and ``version`` (its payload counter) are the
payload's order as its manifest states it, so a tag is bound to exactly one order: the policy accepts a
payload only if it orders strictly after the loaded one (:mod:`pher_msgs_py.weights`, "Order"). The length
prefixes make the split points part of what is signed, and the domain tag keeps the tag from being valid for
anything else signed with the same key; its version (``v2``, since the run and order are bound) keeps a tag
of the older scheme (``v1``: manifest and payload only) from verifying. The tag travels as a third labelled
segment ``hmac_sha256`` (32 bytes). It is compared in constant time (:func:`hmac.compare_digest`).

Where the key comes from (:func:`load_stack_key`), first match wins:

1. ``PHER_STACK_KEY``: the key itself (its UTF-8 bytes), at least :data:`MIN_KEY_BYTES` bytes.
2. ``PHER_STACK_KEY_FILE``: a file holding the key (surrounding whitespace stripped). It must be a regular
   file readable by its owner only (mode ``0600`` or ``0400``): a key that others can read is no key.

No key: payloads are sent unsigned, and a receiver without a key ignores any tag (localhost only; run_stack
requires a key with ``--discovery subnet``). What a tag alone does not stop: replaying a recorded signed
payload (the policy refuses one that is not newer than the one it loaded, see the policy core), and anyone
who holds the key.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import stat
import struct
from collections.abc import Mapping
from pathlib import Path

KEY_VARIABLE = "PHER_STACK_KEY"
KEY_FILE_VARIABLE = "PHER_STACK_KEY_FILE"
MIN_KEY_BYTES = 16
TAG_LABEL = "hmac_sha256"
TAG_BYTES = hashlib.sha256().digest_size
DOMAIN_TAG = b"pher_weights/hmac-sha256/v2\x00"
MAX_U64 = 2**64 - 1


class StackKeyError(ValueError):
    """The key is missing where required, too short, or its file is unreadable or readable by others."""


def read_key_file(path: Path) -> bytes:
    """The key in ``path``; raises :class:`StackKeyError` unless it is a regular file only its owner can read."""
    try:
        info = path.stat()
    except OSError as error:
        raise StackKeyError(f"key file {path}: {error.strerror}") from None
    if not stat.S_ISREG(info.st_mode):
        raise StackKeyError(f"key file {path}: not a regular file")
    if info.st_mode & 0o077:
        raise StackKeyError(
            f"key file {path}: mode {stat.S_IMODE(info.st_mode):04o} lets others read it; run chmod 600 {path}"
        )
    key = path.read_bytes().strip()
    return check_key(key, f"key file {path}")


def check_key(key: bytes, where: str) -> bytes:
    if len(key) < MIN_KEY_BYTES:
        raise StackKeyError(f"{where}: the key has {len(key)} bytes, at least {MIN_KEY_BYTES} are needed")
    return key


def load_stack_key(environ: Mapping[str, str] | None = None) -> bytes | None:
    """The key from ``PHER_STACK_KEY`` or ``PHER_STACK_KEY_FILE`` (see the module docstring), or None."""
    env = os.environ if environ is None else environ
    text = env.get(KEY_VARIABLE)
    if text:
        return check_key(text.encode("utf-8"), KEY_VARIABLE)
    path = env.get(KEY_FILE_VARIABLE)
    if path:
        return read_key_file(Path(path))
    return None


def weights_tag(key: bytes, manifest: bytes, payload: bytes, run_id: str, incarnation_ns: int, version: int) -> bytes:
    """The tag of the module docstring; ``ValueError`` unless ``incarnation_ns`` and ``version`` are unsigned
    64-bit integers."""
    if not (0 <= incarnation_ns <= MAX_U64 and 0 <= version <= MAX_U64):
        raise ValueError(f"incarnation_ns {incarnation_ns} and version {version} must be unsigned 64-bit integers")
    run = run_id.encode("utf-8")
    mac = hmac.new(key, DOMAIN_TAG, hashlib.sha256)
    mac.update(struct.pack("<Q", len(run)))
    mac.update(run)
    mac.update(struct.pack("<QQQ", incarnation_ns, version, len(manifest)))
    mac.update(manifest)
    mac.update(payload)
    return mac.digest()


def tag_matches(
    key: bytes, manifest: bytes, payload: bytes, run_id: str, incarnation_ns: int, version: int, tag: bytes
) -> bool:
    """Constant-time check of ``tag`` against :func:`weights_tag` (False for an order out of range)."""
    if not (0 <= incarnation_ns <= MAX_U64 and 0 <= version <= MAX_U64):
        return False
    return hmac.compare_digest(weights_tag(key, manifest, payload, run_id, incarnation_ns, version), tag)
