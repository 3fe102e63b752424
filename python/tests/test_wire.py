"""decswarm.wire against the golden bytes the Rust codec test also reads."""

from __future__ import annotations

import json
import random
import re

import pytest

from conftest import ROOT
from decswarm import wire

FIXTURE = json.loads((ROOT / "crates" / "proto" / "golden" / "wire.json").read_text())


def test_the_version_is_the_rust_codecs():
    codec = (ROOT / "crates" / "proto" / "src" / "codec.rs").read_text()
    (rust,) = re.findall(r"pub const WIRE_VERSION: u8 = (\d+);", codec)
    assert wire.WIRE_VERSION == int(rust)
    assert all(bytes.fromhex(e["bytes"])[0] == wire.WIRE_VERSION for e in FIXTURE)


def test_the_fixture_covers_every_type_and_nothing_else():
    assert {e["type"] for e in FIXTURE} == set(wire.TYPES)


@pytest.mark.parametrize("entry", FIXTURE, ids=[f"{i}-{e['type']}" for i, e in enumerate(FIXTURE)])
def test_golden_bytes_both_ways(entry):
    b = bytes.fromhex(entry["bytes"])
    assert wire.encode(entry["type"], entry["value"]) == b
    assert wire.decode(entry["type"], b) == entry["value"]


def test_every_cut_and_every_wrong_byte_is_a_decode_error():
    rng = random.Random(7)
    for e in FIXTURE:
        b = bytes.fromhex(e["bytes"])
        for n in range(len(b)):
            with pytest.raises(wire.DecodeError):
                wire.decode(e["type"], b[:n])
        with pytest.raises(wire.DecodeError, match="1 trailing bytes"):
            wire.decode(e["type"], b + b"\0")
        with pytest.raises(wire.DecodeError, match=f"wire version {wire.WIRE_VERSION + 1}"):
            wire.decode(e["type"], bytes([wire.WIRE_VERSION + 1]) + b[1:])
        # A flipped byte gives another value or a DecodeError, never another exception.
        for _ in range(50):
            m = bytearray(b)
            m[rng.randrange(1, len(m))] = rng.randrange(256) if len(m) > 1 else 0
            try:
                wire.decode(e["type"], bytes(m))
            except wire.DecodeError:
                pass
    for _ in range(2000):
        junk = bytes([wire.WIRE_VERSION]) + rng.randbytes(rng.randrange(64))
        for t in wire.TYPES:
            try:
                wire.decode(t, junk)
            except wire.DecodeError:
                pass


def test_a_value_that_does_not_fit_its_type_is_refused_where_it_is_wrong():
    state = next(e["value"] for e in FIXTURE if e["type"] == "UavStateMsg")
    with pytest.raises(ValueError, match=r"UavStateMsg.id: -1 is not a u32"):
        wire.encode("UavStateMsg", {**state, "id": -1})
    with pytest.raises(ValueError, match=r"UavStateMsg: no field 'goal'"):
        wire.encode("UavStateMsg", {k: v for k, v in state.items() if k != "goal"})
    with pytest.raises(ValueError, match=r"UavStateMsg.state: 3 items, the type has 5"):
        wire.encode("UavStateMsg", {**state, "state": [0.0, 0.0, 0.0]})
    with pytest.raises(ValueError, match=r"Ctl.Link.Down.a: 'uav-01' is not an agent name"):
        wire.encode("Ctl", {"Link": {"Down": {"a": "uav-01", "b": "uav-2"}}})
    with pytest.raises(ValueError, match=r"Ctl: no variant 'Halt'"):
        wire.encode("Ctl", "Halt")
    with pytest.raises(ValueError, match="unknown message type"):
        wire.encode("Telegram", {})
    assert not wire.finite({**state, "goal": [float("nan"), 0.0]}) and wire.finite(state)
