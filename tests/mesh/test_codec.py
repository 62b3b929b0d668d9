"""The observation-sharing message codec: roundtrip, sizes, authentication, rejections, fuzzing, key files."""

from __future__ import annotations

import hashlib
import hmac
import random
import struct
from pathlib import Path

import pytest

from companion.mesh_link import DecodeReason, MeshDecodeError, MeshKeyError, ShareMessage
from companion.mesh_link.codec import (
    HEADER_BYTES,
    MAX_CELLS,
    MAX_DATAGRAM_BYTES,
    MIN_DATAGRAM_BYTES,
    TAG_BYTES,
    VERSION,
    decode,
    encode,
    encoded_size,
    load_key,
)
from tests.mesh.conftest import KEY


def full_message(n_cells: int = 374, explored: frozenset[int] | None = None) -> ShareMessage:
    return ShareMessage(
        sender_id=2, sequence=0xDEADBEEF, timestamp_s=123.456, n_cells=n_cells,
        explored=frozenset(range(0, n_cells, 3)) if explored is None else explored,
        target_detected=True, target_x_m=-7.25, target_y_m=12.5, detector_id=1,
        latest_cell=n_cells - 1, explorer_id=0, x_m=3.14, y_m=-2.72, altitude_m=1.5,
    )


def resign(body: bytes, key: bytes = KEY) -> bytes:
    """A datagram with a valid tag over ``body`` (to reach the content checks)."""
    return body + hmac.new(key, body, hashlib.sha256).digest()[:TAG_BYTES]


def reason_of(data: bytes, **kwargs: object) -> str:
    with pytest.raises(MeshDecodeError) as err:
        decode(data, KEY, **kwargs)  # type: ignore[arg-type]
    return err.value.reason


# ---------------------------------------------------------------------------------------------------------
# roundtrip and sizes


def test_roundtrip_every_field() -> None:
    m = full_message()
    got = decode(encode(m, KEY), KEY, grid_cells=374)
    assert got == m
    for f in ("sender_id", "sequence", "n_cells", "explored", "target_detected", "detector_id", "latest_cell",
              "explorer_id"):
        assert getattr(got, f) == getattr(m, f), f
    for f in ("timestamp_s", "target_x_m", "target_y_m", "x_m", "y_m", "altitude_m"):
        assert getattr(got, f) == pytest.approx(getattr(m, f), abs=1e-9), f


def test_roundtrip_without_detection_or_latest_cell() -> None:
    m = ShareMessage(sender_id=0, n_cells=156)
    got = decode(encode(m, KEY), KEY)
    assert got == m and got.detector_id is None and got.latest_cell is None and got.explorer_id is None


def test_quantisation_cm_and_ms() -> None:
    m = ShareMessage(sender_id=0, timestamp_s=1.23456, n_cells=10, x_m=1.234, y_m=-1.236, altitude_m=0.004)
    got = decode(encode(m, KEY), KEY)
    assert got.timestamp_s == pytest.approx(1.235) and got.x_m == pytest.approx(1.23)
    assert got.y_m == pytest.approx(-1.24) and got.altitude_m == 0.0


@pytest.mark.parametrize("pattern", ["empty", "front", "alternate", "random", "full"])
@pytest.mark.parametrize("name", ["one", "two"])
def test_roundtrip_cell_sets_and_size_goal(grid_cells: dict[str, int], name: str, pattern: str) -> None:
    n = grid_cells[name]
    rng = random.Random(n)
    cells = {
        "empty": set(), "front": set(range(n // 2)), "alternate": set(range(0, n, 2)),
        "random": {c for c in range(n) if rng.random() < 0.5}, "full": set(range(n)),
    }[pattern]
    m = full_message(n, frozenset(cells))
    data = encode(m, KEY)
    assert decode(data, KEY, grid_cells=n).explored == m.explored
    assert len(data) == encoded_size(m) <= HEADER_BYTES + (n + 7) // 8 + TAG_BYTES
    assert len(data) <= 128  # the goal, met on both scenarios whatever the explored set


def test_run_length_chosen_when_shorter() -> None:
    n = 374
    assert encoded_size(ShareMessage(0, n_cells=n)) == HEADER_BYTES + 2 + TAG_BYTES  # one run of 374
    assert encoded_size(ShareMessage(0, n_cells=n, explored=range(n))) == HEADER_BYTES + 3 + TAG_BYTES  # 0, 374
    assert encoded_size(ShareMessage(0, n_cells=n, explored=range(0, n, 2))) == HEADER_BYTES + 47 + TAG_BYTES


def test_largest_grid_fits_one_datagram() -> None:
    m = ShareMessage(0, n_cells=MAX_CELLS, explored=range(0, MAX_CELLS, 2))
    data = encode(m, KEY)
    assert len(data) <= MAX_DATAGRAM_BYTES
    assert decode(data, KEY).explored == m.explored


@pytest.mark.parametrize(
    "kwargs",
    [
        {"sender_id": 255}, {"sender_id": -1}, {"sequence": 2**64}, {"mission": -1}, {"timestamp_s": -1.0},
        {"n_cells": 0}, {"n_cells": MAX_CELLS + 1}, {"explored": {10}}, {"target_detected": True},
        {"detector_id": 1}, {"target_x_m": 1.0}, {"latest_cell": 3}, {"explorer_id": 1},
        {"latest_cell": 10, "explorer_id": 1}, {"x_m": 400.0}, {"altitude_m": float("nan")},
    ],
)
def test_invalid_message_rejected_at_construction(kwargs: dict[str, object]) -> None:
    fields: dict[str, object] = {"sender_id": 0, "n_cells": 10, **kwargs}
    with pytest.raises(ValueError):
        ShareMessage(**fields)  # type: ignore[arg-type]


def test_short_key_refused() -> None:
    with pytest.raises(ValueError, match="at least 16 bytes"):
        encode(ShareMessage(0), b"short")


# ---------------------------------------------------------------------------------------------------------
# rejections


def test_wrong_key_is_forged() -> None:
    data = encode(full_message(), KEY)
    with pytest.raises(MeshDecodeError) as err:
        decode(data, b"x" * 32)
    assert err.value.reason == "forged" and isinstance(err.value, ValueError)


@pytest.mark.parametrize("index", [-1, -TAG_BYTES, 1, 5, HEADER_BYTES, HEADER_BYTES + 3])
def test_flipped_byte_is_forged(index: int) -> None:
    data = bytearray(encode(full_message(), KEY))
    data[index] ^= 0x01
    assert reason_of(bytes(data)) == DecodeReason.FORGED


def test_truncated_oversized_random() -> None:
    data = encode(full_message(), KEY)
    assert reason_of(b"") == "truncated"
    assert reason_of(data[:MIN_DATAGRAM_BYTES - 1]) == "truncated"
    assert reason_of(data[:-1]) == "forged"  # long enough, but the tag no longer matches
    assert reason_of(data + bytes(MAX_DATAGRAM_BYTES)) == "oversized"
    rng = random.Random(1)
    for _ in range(50):
        junk = bytes([VERSION]) + rng.randbytes(rng.randrange(MIN_DATAGRAM_BYTES, 200))
        assert reason_of(junk) == "forged"


def test_bad_version() -> None:
    data = bytearray(encode(full_message(), KEY))
    data[0] = 1  # version 1 had no mission: refused, not misread
    with pytest.raises(MeshDecodeError, match="version 1") as err:
        decode(bytes(data), KEY)
    assert err.value.reason == DecodeReason.BAD_VERSION


def test_grid_mismatch() -> None:
    data = encode(full_message(156), KEY)
    assert reason_of(data, grid_cells=374) == "grid_mismatch"
    assert decode(data, KEY, grid_cells=156).n_cells == 156


def _body(m: ShareMessage) -> bytearray:
    return bytearray(encode(m, KEY)[:-TAG_BYTES])


@pytest.mark.parametrize(
    "mutate",
    [
        lambda b: b.__setitem__(1, b[1] | 0x80),  # unknown flag
        lambda b: b.__setitem__(2, 255),  # sender id "none"
        lambda b: b.__setitem__(3, 255),  # detected without a detector
        lambda b: b.__setitem__(1, b[1] & ~0x01),  # not detected, target fields still set
        lambda b: b.__setitem__(1, b[1] & ~0x02),  # no latest cell, latest fields still set
        lambda b: struct.pack_into("<H", b, 29, 9999),  # latest cell beyond the grid
        lambda b: struct.pack_into("<H", b, 37, 0),  # n_cells 0
        lambda b: b.__setitem__(len(b) - 1, 0xFF),  # bitset padding bits set (374 = 46 * 8 + 6)
        lambda b: b.pop(),  # bitset one byte short
        lambda b: b.append(0),  # bitset one byte long
    ],
)
def test_authentic_but_malformed(mutate: object) -> None:
    body = _body(full_message(374, frozenset(range(0, 374, 2))))
    mutate(body)  # type: ignore[operator]
    assert reason_of(resign(bytes(body))) == "malformed"


@pytest.mark.parametrize("cells", [b"\x80", b"\xf6\x02\x00", b"\x00\x00\xf6\x02", b"\xf5\x02", b"\xf6\x02\x01",
                                   b"\xf6\x82\x00", b"\xff\xff\xff\x7f"])
def test_bad_run_lengths_are_malformed(cells: bytes) -> None:
    body = _body(ShareMessage(0, n_cells=374))  # empty set: run-length coded, one varint of 374 = f6 02
    assert body[HEADER_BYTES:] == b"\xf6\x02"
    assert reason_of(resign(bytes(body[:HEADER_BYTES]) + cells)) == "malformed"


def test_run_length_not_shorter_is_malformed() -> None:
    body = _body(ShareMessage(0, n_cells=8))  # runs "8" = 1 byte, bitset = 1 byte: raw is used
    body[1] |= 0x04
    body[HEADER_BYTES:] = b"\x08"
    assert reason_of(resign(bytes(body))) == "malformed"


# ---------------------------------------------------------------------------------------------------------
# fuzzing


def _mutate(rng: random.Random, valid: list[bytes]) -> tuple[bytes, bool]:
    """One mutated datagram and whether to re-sign it (to exercise the content checks)."""
    base = bytearray(rng.choice(valid))
    kind = rng.randrange(7)
    if kind == 0:
        return rng.randbytes(rng.randrange(0, 1400)), False
    if kind == 1:  # bit flips anywhere
        for _ in range(rng.randrange(1, 9)):
            i = rng.randrange(len(base) * 8)
            base[i // 8] ^= 1 << (i % 8)
        return bytes(base), False
    body = base[:-TAG_BYTES]
    if kind == 2:  # bit flips in the body, re-signed
        for _ in range(rng.randrange(1, 5)):
            i = rng.randrange(len(body) * 8)
            body[i // 8] ^= 1 << (i % 8)
    elif kind == 3:  # truncated / extended body, re-signed
        cut = rng.randrange(0, len(body) + 1)
        body = body[:cut] + rng.randbytes(rng.randrange(0, 8))
    elif kind == 4:  # random cell bytes after a valid header, re-signed
        body = body[:HEADER_BYTES] + rng.randbytes(rng.randrange(0, 60))
        if rng.random() < 0.5:
            body[1] ^= 0x04
    elif kind == 5:  # random header fields, re-signed
        body[rng.randrange(1, HEADER_BYTES)] = rng.randrange(256)
    else:  # byte inserted or deleted
        i = rng.randrange(len(base))
        if rng.random() < 0.5:
            del base[i]
        else:
            base.insert(i, rng.randrange(256))
        return bytes(base), False
    return bytes(body), True


def test_fuzz_20000_mutations_raise_only_mesh_decode_error() -> None:
    rng = random.Random(20_000)
    valid = [encode(full_message(n, frozenset(c for c in range(n) if rng.random() < p)), KEY)
             for n in (1, 8, 9, 156, 374) for p in (0.0, 0.1, 0.5, 1.0)]
    reasons: dict[str, int] = {}
    decoded = 0
    for _ in range(20_000):
        data, sign = _mutate(rng, valid)
        if sign:
            data = resign(data)
        try:
            m = decode(data, KEY)
        except MeshDecodeError as e:
            assert isinstance(e.reason, DecodeReason)
            reasons[e.reason] = reasons.get(e.reason, 0) + 1
        else:  # a re-signed mutation can be a valid message: then it re-encodes to the same bytes
            assert encode(m, KEY) == data
            decoded += 1
    assert {"forged", "malformed", "truncated", "bad_version"} <= set(reasons)
    assert decoded > 0


# ---------------------------------------------------------------------------------------------------------
# key file


def test_load_key_hex_and_raw(tmp_path: Path) -> None:
    hex_file = tmp_path / "hex.key"
    hex_file.write_text(KEY.hex() + "\n")
    assert load_key(hex_file) == KEY
    raw_file = tmp_path / "raw.key"
    raw = bytes(range(200, 232))
    raw_file.write_bytes(raw)
    assert load_key(raw_file) == raw
    text_file = tmp_path / "pass.key"
    text_file.write_bytes(b"correct horse battery staple")
    assert load_key(text_file) == b"correct horse battery staple"


@pytest.mark.parametrize(
    ("content", "problem"),
    [(None, "no such file"), (b"", "empty"), (b"  \n", "empty"), (b"00112233445566778899aabbccddee", "too short"),
     (b"short key", "too short")],
)
def test_load_key_rejects(tmp_path: Path, content: bytes | None, problem: str) -> None:
    path = tmp_path / "mesh.key"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(MeshKeyError, match=problem) as err:
        load_key(path)
    assert str(path) in str(err.value)
