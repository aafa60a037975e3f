"""The stack key (PHER_STACK_KEY / a 0600 key file) and HMAC-SHA256-signed weights, without DDS."""

from __future__ import annotations

import array
from pathlib import Path

import numpy as np
import pytest

from pher_msgs_py import ContractError, Violation, WeightsPayload
from pher_msgs_py.ros_messages import to_msg
from pher_msgs_py.stack_key import (
    KEY_FILE_VARIABLE,
    KEY_VARIABLE,
    TAG_BYTES,
    StackKeyError,
    load_stack_key,
    tag_matches,
    weights_tag,
)
from pher_msgs_py.weights import INCARNATION_KEY

KEY = b"a-shared-key-of-32-bytes-for-ok!"
OTHER_KEY = b"a-rogue-key-nobody-else-knows!!!"


def payload(version: int = 1) -> WeightsPayload:
    rng = np.random.default_rng(version)
    return WeightsPayload(version, {"w": rng.normal(size=(3, 2)).astype(np.float32), "b": rng.normal(size=4)}, {"x": 1})


def test_the_key_comes_from_the_variable_first_then_the_file(tmp_path: Path) -> None:
    key_file = tmp_path / "key"
    key_file.write_bytes(OTHER_KEY + b"\n")
    key_file.chmod(0o600)
    assert load_stack_key({}) is None
    assert load_stack_key({KEY_FILE_VARIABLE: str(key_file)}) == OTHER_KEY  # trailing newline stripped
    assert load_stack_key({KEY_VARIABLE: KEY.decode(), KEY_FILE_VARIABLE: str(key_file)}) == KEY


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o660])
def test_a_key_file_others_can_read_is_refused(tmp_path: Path, mode: int) -> None:
    key_file = tmp_path / "key"
    key_file.write_bytes(KEY)
    key_file.chmod(mode)
    with pytest.raises(StackKeyError, match="chmod 600"):
        load_stack_key({KEY_FILE_VARIABLE: str(key_file)})


def test_short_missing_and_non_regular_keys_are_refused(tmp_path: Path) -> None:
    with pytest.raises(StackKeyError, match="at least 16"):
        load_stack_key({KEY_VARIABLE: "short"})
    with pytest.raises(StackKeyError, match="No such file"):
        load_stack_key({KEY_FILE_VARIABLE: str(tmp_path / "missing")})
    with pytest.raises(StackKeyError, match="not a regular file"):
        load_stack_key({KEY_FILE_VARIABLE: str(tmp_path)})


def test_signed_weights_round_trip_with_the_key_and_decode_without_one() -> None:
    message = to_msg(payload(), KEY)
    assert [d.label for d in message.layout.dim] == ["manifest", "payload", "hmac_sha256"]
    assert message.layout.dim[2].size == TAG_BYTES
    assert WeightsPayload.from_msg(message, KEY).equals(payload())
    assert WeightsPayload.from_msg(message).equals(payload())  # localhost without a key: tag not checked


def test_the_tag_is_the_documented_hmac() -> None:
    import hashlib
    import hmac
    import struct

    signed = WeightsPayload(7, payload().tensors, {**payload().metadata, INCARNATION_KEY: 1_234})
    message = to_msg(signed, KEY)
    data = bytes(message.data)
    m, p = message.layout.dim[0].size, message.layout.dim[1].size
    prefix = b"pher_weights/hmac-sha256/v2\x00" + struct.pack("<Q", 3) + b"r17" + struct.pack("<QQQ", 1_234, 7, m)
    expected = hmac.new(KEY, prefix + data[:m] + data[m : m + p], hashlib.sha256).digest()
    assert to_msg(signed, KEY, "r17").data[m + p :].tobytes() == expected
    assert data[m + p :] != expected  # the same payload for the single-host run ""
    assert expected == weights_tag(KEY, data[:m], data[m : m + p], "r17", 1_234, 7)


def test_the_tag_binds_the_run_id_the_incarnation_and_the_version() -> None:
    manifest, body = b'{"a": 1}', b"payload"
    tag = weights_tag(KEY, manifest, body, "r1", 5, 9)
    assert tag_matches(KEY, manifest, body, "r1", 5, 9, tag)
    assert not tag_matches(KEY, manifest, body, "r2", 5, 9, tag) and not tag_matches(KEY, manifest, body, "", 5, 9, tag)
    assert not tag_matches(KEY, manifest, body, "r1", 6, 9, tag)
    assert not tag_matches(KEY, manifest, body, "r1", 5, 10, tag)
    assert not tag_matches(KEY, manifest, body, "r1", -1, 9, tag)
    assert not tag_matches(KEY, manifest, body, "r1", 5, 2**64, tag)


def test_a_payload_signed_for_another_run_does_not_verify() -> None:
    message = to_msg(payload(), KEY, "run_a")
    assert WeightsPayload.from_msg(message, KEY, "run_a").equals(payload())
    with pytest.raises(ContractError) as error:
        WeightsPayload.from_msg(message, KEY, "run_b")
    assert error.value.violation is Violation.SIGNATURE


def test_a_tag_of_the_older_scheme_does_not_verify() -> None:
    """A payload signed as before the run and version were bound (domain v1, no order prefix) is refused."""
    import hashlib
    import hmac
    import struct

    message = to_msg(payload(), KEY)
    data = bytearray(bytes(message.data))
    m, p = message.layout.dim[0].size, message.layout.dim[1].size
    v1 = hmac.new(KEY, b"pher_weights/hmac-sha256/v1\x00" + struct.pack("<Q", m) + data[: m + p], hashlib.sha256)
    data[m + p :] = v1.digest()
    message.data = array.array("B", bytes(data))
    with pytest.raises(ContractError) as error:
        WeightsPayload.from_msg(message, KEY)
    assert error.value.violation is Violation.SIGNATURE


def test_a_wrong_key_or_no_signature_is_rejected_as_a_signature_violation() -> None:
    with pytest.raises(ContractError) as wrong:
        WeightsPayload.from_msg(to_msg(payload(), OTHER_KEY), KEY)
    assert wrong.value.violation is Violation.SIGNATURE
    with pytest.raises(ContractError) as unsigned:
        WeightsPayload.from_msg(to_msg(payload()), KEY)
    assert unsigned.value.violation is Violation.SIGNATURE


@pytest.mark.parametrize("where", ["manifest", "payload", "tag"])
def test_any_altered_byte_fails_the_signature(where: str) -> None:
    message = to_msg(payload(), KEY)
    raw = bytearray(bytes(message.data))
    m, p = message.layout.dim[0].size, message.layout.dim[1].size
    index = {"manifest": m // 2, "payload": m + p // 2, "tag": m + p + 3}[where]
    raw[index] ^= 0x01
    message.data = array.array("B", bytes(raw))
    with pytest.raises(ContractError) as error:
        WeightsPayload.from_msg(message, KEY)
    assert error.value.violation is Violation.SIGNATURE


def test_a_shifted_split_between_manifest_and_payload_fails_the_signature() -> None:
    """Moving the boundary keeps the concatenated bytes; the signed length prefix catches it."""
    message = to_msg(payload(), KEY)
    message.layout.dim[0].size -= 1
    message.layout.dim[1].size += 1
    message.layout.dim[1].stride -= 1
    with pytest.raises(ContractError) as error:
        WeightsPayload.from_msg(message, KEY)
    assert error.value.violation is Violation.SIGNATURE


def test_a_tag_of_the_wrong_size_is_a_layout_error() -> None:
    message = to_msg(payload(), KEY)
    message.data = array.array("B", bytes(message.data)[:-1])
    message.layout.dim[2].size -= 1
    with pytest.raises(ContractError) as error:
        WeightsPayload.from_msg(message, KEY)
    assert error.value.violation is Violation.WRONG_SIZE
