"""The wire format of every message a UAV agent sends or receives (docs/wire.md).

A payload is the version byte, then bincode 2 in its "standard" configuration of the
message's serde form: little-endian; u32 and u64, lengths and enum variant indices as
varints (below 251 one byte; 251, 252, 253 then a u16, u32 or u64); f64 as 8 bytes;
bool and Option's tag as one byte; a string as its length and UTF-8.

Values are the serde JSON form of the Rust types, as `crates/proto/golden/wire.json`
holds them: a struct is a dict by field name, a fixed array or a tuple a list, an Option
None or its value, a unit variant its name (`"Stop"`), any other variant a one-key dict
(`{"Link": {"Down": {"a": "uav-1", "b": "uav-2"}}}`), an agent id its name (`"uav-3"`).

    >>> from decswarm import wire
    >>> wire.encode("Ctl", "Stop")
    b'\\n\\x01'
    >>> wire.decode("Ctl", b"\\n\\x01")
    'Stop'
"""

from __future__ import annotations

import math
import re
import struct
from typing import Any

__all__ = ["WIRE_VERSION", "TYPES", "DecodeError", "encode", "decode", "tick_near"]

#: The version byte every message starts with (`crates/proto/src/codec.rs`).
WIRE_VERSION = 12

#: The largest message decode accepts, as the Rust codec (a hostile length prefix cannot
#: make it allocate more).
MAX_MESSAGE_BYTES = 16 << 20

#: The most items a list in an agent's message may hold (`msg.rs`'s MAX_ITEMS: a UAV
#: measures at most every target, and a run has at most 1000 UAVs). Decode refuses a longer
#: list before it reads an item, so a small message cannot make it build a huge value; the
#: Rust side decodes it, then drops it as invalid. Only the orchestrator's configuration
#: reply, which no agent may send, is exempt.
MAX_ITEMS = 1000

#: Types decoded without the MAX_ITEMS bound.
_UNBOUNDED = {"ConfigReply"}


class DecodeError(ValueError):
    """Bytes that are not a message of the type: empty, another version, a malformed body
    or trailing bytes (the Rust codec's four cases)."""


# A schema is a tuple: ("u32",), ("u64",), ("f64",), ("bool",), ("str",), ("agent",),
# ("vec", S), ("arr", S, n), ("opt", S), ("tuple", S, ...), ("struct", [(name, S), ...]),
# ("enum", [(variant, S or None), ...]) where S of a variant is a struct (named fields),
# another schema (a newtype variant) or None (a unit variant).
U32, U64, F64, BOOL, STR, AGENT = ("u32",), ("u64",), ("f64",), ("bool",), ("str",), ("agent",)


def vec(s):
    return ("vec", s)


def arr(s, n):
    return ("arr", s, n)


def opt(s):
    return ("opt", s)


def tup(*s):
    return ("tuple", *s)


def struct_(*fields):
    return ("struct", list(fields))


def enum(*variants):
    return ("enum", list(variants))


MEASUREMENT = struct_(("target", U32), ("z", arr(F64, 2)), ("r", arr(F64, 4)))
NAV_SCOPE = struct_(("near", vec(U32)), ("watch", vec(U32)))
TARGET_ESTIMATE = struct_(("target", U32), ("x", vec(F64)), ("p", vec(F64)))
TRACK_RECORD = struct_(
    ("target", U32),
    ("x_prior", vec(F64)),
    ("p_prior", vec(F64)),
    ("z", vec(arr(F64, 2))),
    ("r", vec(arr(F64, 4))),
    ("x", vec(F64)),
    ("p", vec(F64)),
)
WIRE_STATUS = enum(("Converged", None), ("MaxIterations", None), ("Deadline", None), ("Failed", None))
LINK_CMD = enum(
    ("Down", struct_(("a", AGENT), ("b", AGENT))),
    ("Up", struct_(("a", AGENT), ("b", AGENT))),
    ("Loss", struct_(("link", opt(tup(AGENT, AGENT))), ("p", F64))),
    ("Delay", struct_(("a", AGENT), ("b", AGENT), ("ms", F64))),
    (
        "Burst",
        struct_(
            ("link", opt(tup(AGENT, AGENT))),
            ("chain", struct_(("loss_good", F64), ("loss_bad", F64), ("burst_ticks", F64), ("gap_ticks", F64))),
        ),
    ),
)

#: Every message type a UAV agent sends or receives, by its Rust name.
TYPES: dict[str, tuple] = {
    "ConfigReply": struct_(
        ("scenario_toml", STR),
        ("goals", vec(arr(F64, 3))),
        ("observes", vec(U32)),
        ("edges", vec(tup(U32, U32))),
        ("starts", vec(arr(F64, 5))),
    ),
    "Nav": struct_(
        ("tick", U64),
        ("state", arr(F64, 5)),
        ("meas", vec(MEASUREMENT)),
        ("scope", opt(NAV_SCOPE)),
        ("goal", arr(F64, 3)),
    ),
    "UavStateMsg": struct_(
        ("tick", U64),
        ("id", U32),
        ("state", arr(F64, 5)),
        ("goal", arr(F64, 3)),
        ("estimates", vec(TARGET_ESTIMATE)),
        ("meas", vec(MEASUREMENT)),
    ),
    "ControlMsg": struct_(
        ("tick", U64),
        ("id", U32),
        ("f", F64),
        ("phi", F64),
        ("climb", F64),
        ("solve_us", F64),
        ("cpu_us", F64),
        ("status", WIRE_STATUS),
        ("neighbours", vec(U32)),
        ("tracks", vec(TRACK_RECORD)),
        ("safety", BOOL),
    ),
    "Plan": struct_(
        ("tick", U64),
        ("controls", vec(tup(U32, arr(F64, 2)))),
        ("solve_us", F64),
        ("cpu_us", F64),
        ("status", WIRE_STATUS),
        ("tracks", vec(TRACK_RECORD)),
        ("overridden", vec(U32)),
    ),
    "Ctl": enum(
        ("Start", None),
        ("Stop", None),
        ("FaultsApplied", struct_(("tick", U64), ("killed", vec(AGENT)))),
        ("Link", LINK_CMD),
        ("Goals", struct_(("goals", vec(arr(F64, 3))))),
    ),
    "ErrorReport": struct_(("malformed", U64), ("version", U64), ("stale", U64), ("late", U64)),
}

# An agent's name: its role, a dash, its index in digits without a leading zero.
AGENT_NAME = re.compile(r"(uav|sensor|central|world)-(0|[1-9][0-9]*)")
LIMITS = {"u32": 2**32 - 1, "u64": 2**64 - 1}


def encode(type_name: str, value: Any) -> bytes:
    """The payload of a message: the version byte, then the value's bincode. A value that
    does not fit the type (a missing field, a negative u32, a bad agent name) raises
    ValueError naming where."""
    out = bytearray([WIRE_VERSION])
    _put(out, _schema(type_name), value, type_name)
    return bytes(out)


def decode(type_name: str, payload: bytes) -> Any:
    """The value of a payload, refusing an empty one, another version, a malformed body
    and trailing bytes (DecodeError)."""
    schema = _schema(type_name)
    b = bytes(payload)
    if not b:
        raise DecodeError("empty message")
    if b[0] != WIRE_VERSION:
        raise DecodeError(f"wire version {b[0]}, expected {WIRE_VERSION}")
    if len(b) - 1 > MAX_MESSAGE_BYTES:
        raise DecodeError(f"malformed body: {len(b) - 1} bytes, over the limit of {MAX_MESSAGE_BYTES}")
    r = _Reader(b, 1, None if type_name in _UNBOUNDED else MAX_ITEMS)
    try:
        value = r.take(schema)
    except (IndexError, struct.error, UnicodeDecodeError) as e:
        raise DecodeError(f"malformed body: {e}") from e
    if r.i != len(b):
        raise DecodeError(f"{len(b) - r.i} trailing bytes after the message")
    return value


def _schema(type_name: str) -> tuple:
    try:
        return TYPES[type_name]
    except KeyError:
        raise ValueError(f"unknown message type {type_name!r}; known: {', '.join(TYPES)}") from None


def _varint(out: bytearray, n: int) -> None:
    if n < 251:
        out.append(n)
    elif n < 2**16:
        out.append(251)
        out += n.to_bytes(2, "little")
    elif n < 2**32:
        out.append(252)
        out += n.to_bytes(4, "little")
    else:
        out.append(253)
        out += n.to_bytes(8, "little")


def _put(out: bytearray, s: tuple, v: Any, at: str) -> None:
    kind = s[0]
    if kind in LIMITS:
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= LIMITS[kind]:
            raise ValueError(f"{at}: {v!r} is not a {kind}")
        _varint(out, v)
    elif kind == "f64":
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"{at}: {v!r} is not a number")
        out += struct.pack("<d", float(v))
    elif kind == "bool":
        if not isinstance(v, bool):
            raise ValueError(f"{at}: {v!r} is not a bool")
        out.append(1 if v else 0)
    elif kind in ("str", "agent"):
        if not isinstance(v, str) or (kind == "agent" and not AGENT_NAME.fullmatch(v)):
            raise ValueError(f"{at}: {v!r} is not {'an agent name' if kind == 'agent' else 'a string'}")
        raw = v.encode("utf-8")
        _varint(out, len(raw))
        out += raw
    elif kind == "vec":
        _list(v, at)
        _varint(out, len(v))
        for i, x in enumerate(v):
            _put(out, s[1], x, f"{at}[{i}]")
    elif kind == "arr":
        _list(v, at)
        if len(v) != s[2]:
            raise ValueError(f"{at}: {len(v)} items, the type has {s[2]}")
        for i, x in enumerate(v):
            _put(out, s[1], x, f"{at}[{i}]")
    elif kind == "tuple":
        _list(v, at)
        if len(v) != len(s) - 1:
            raise ValueError(f"{at}: {len(v)} items, the tuple has {len(s) - 1}")
        for i, (x, t) in enumerate(zip(v, s[1:])):
            _put(out, t, x, f"{at}[{i}]")
    elif kind == "opt":
        if v is None:
            out.append(0)
        else:
            out.append(1)
            _put(out, s[1], v, at)
    elif kind == "struct":
        if not isinstance(v, dict):
            raise ValueError(f"{at}: {v!r} is not a dict of fields")
        names = [n for n, _ in s[1]]
        extra = set(v) - set(names)
        if extra:
            raise ValueError(f"{at}: unknown fields {sorted(extra)}")
        for name, t in s[1]:
            if name not in v:
                raise ValueError(f"{at}: no field {name!r}")
            _put(out, t, v[name], f"{at}.{name}")
    elif kind == "enum":
        variants = s[1]
        if isinstance(v, str):
            name, inner = v, None
        elif isinstance(v, dict) and len(v) == 1:
            ((name, inner),) = v.items()
        else:
            raise ValueError(f"{at}: {v!r} is not a variant (its name, or a one-key dict)")
        for index, (vn, vs) in enumerate(variants):
            if vn == name:
                if (vs is None) != isinstance(v, str):
                    raise ValueError(f"{at}: variant {name} {'has no' if vs is None else 'needs its'} fields")
                _varint(out, index)
                if vs is not None:
                    _put(out, vs, inner, f"{at}.{name}")
                return
        raise ValueError(f"{at}: no variant {name!r}")
    else:  # pragma: no cover - the schemas above use only these kinds
        raise AssertionError(kind)


def _list(v: Any, at: str) -> None:
    if not isinstance(v, (list, tuple)):
        raise ValueError(f"{at}: {v!r} is not a list")


def tick_near(tick: int, cur: int, back: int, ahead: int) -> bool:
    """Whether a message of tick `tick` is near enough to the current tick `cur` to be
    taken: at most `back` ticks behind or `ahead` ticks ahead (the Rust `tick_near`)."""
    return tick + back >= cur and tick <= cur + ahead


class _Reader:
    def __init__(self, b: bytes, i: int, max_items: int | None):
        self.b, self.i, self.max_items = b, i, max_items

    def byte(self) -> int:
        x = self.b[self.i]
        self.i += 1
        return x

    def raw(self, n: int) -> bytes:
        if self.i + n > len(self.b):
            raise DecodeError(f"malformed body: {n} bytes wanted, {len(self.b) - self.i} left")
        x = self.b[self.i : self.i + n]
        self.i += n
        return x

    def varint(self, limit: int) -> int:
        """A varint of a u32 (limit 2³² − 1) or a u64, as bincode reads it: a u32 takes no
        8-byte form, and a longer form than needed is accepted."""
        t = self.byte()
        widths = {251: 2, 252: 4} if limit == LIMITS["u32"] else {251: 2, 252: 4, 253: 8}
        if t < 251:
            return t
        if t not in widths:
            raise DecodeError(f"malformed body: varint tag {t}")
        return int.from_bytes(self.raw(widths[t]), "little")

    def length(self) -> int:
        n = self.varint(LIMITS["u64"])
        if n > len(self.b) - self.i:
            raise DecodeError(f"malformed body: a length of {n} with {len(self.b) - self.i} bytes left")
        return n

    def take(self, s: tuple) -> Any:
        kind = s[0]
        if kind in LIMITS:
            return self.varint(LIMITS[kind])
        if kind == "f64":
            (x,) = struct.unpack("<d", self.raw(8))
            return x
        if kind == "bool":
            t = self.byte()
            if t > 1:
                raise DecodeError(f"malformed body: bool byte {t}")
            return t == 1
        if kind in ("str", "agent"):
            text = self.raw(self.length()).decode("utf-8")
            if kind == "agent" and not AGENT_NAME.fullmatch(text):
                raise DecodeError(f"malformed body: {text!r} is not an agent name")
            return text
        if kind == "vec":
            n = self.length()
            if self.max_items is not None and n > self.max_items:
                raise DecodeError(f"malformed body: a list of {n} items, over the limit of {self.max_items}")
            return [self.take(s[1]) for _ in range(n)]
        if kind == "arr":
            return [self.take(s[1]) for _ in range(s[2])]
        if kind == "tuple":
            return [self.take(t) for t in s[1:]]
        if kind == "opt":
            t = self.byte()
            if t > 1:
                raise DecodeError(f"malformed body: option tag {t}")
            return self.take(s[1]) if t else None
        if kind == "struct":
            return {name: self.take(t) for name, t in s[1]}
        if kind == "enum":
            variants = s[1]
            index = self.varint(LIMITS["u32"])
            if index >= len(variants):
                raise DecodeError(f"malformed body: variant {index} of {len(variants)}")
            name, vs = variants[index]
            return name if vs is None else {name: self.take(vs)}
        raise AssertionError(kind)  # pragma: no cover


def finite(value: Any) -> bool:
    """Whether every number in a decoded value is finite (the Rust side drops a message
    with a NaN or an infinity as malformed)."""
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, dict):
        return all(finite(v) for v in value.values())
    if isinstance(value, list):
        return all(finite(v) for v in value)
    return True
