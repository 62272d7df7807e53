"""The sync protocol's parsers through Python (ballu_rt._core.sync): valid encodings parse back equal, and
well over 10^5 mutated or arbitrary inputs give a status and an error text, never an exception or a crash.

Each hypothesis example draws a valid encoding (a HELLO, a message, a framed stream), checks its round trip,
then feeds a batch of mutations of it (bit flips, random bytes, truncations, insertions, deletions,
duplicated chunks, length fields set to extremes) to the parser, with invariants on every answer: a HELLO or a
message that parses re-encodes to exactly its bytes (the encodings are canonical); the frame reader's frames
are, re-framed, a prefix of its input, each within the limit, and all of it when it neither failed nor holds
a partial frame."""

from __future__ import annotations

import random

from ballu_rt._core import sync as S
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

MUTATIONS_PER_EXAMPLE = 400
EXAMPLES = 200  # per test: 3 tests x 200 x 400 = 240 000 inputs
EXTREMES = [0, 1, 0x7F, 0xFF, 0xFFFF, 0x7FFF_FFFF, 0xFFFF_FFFF, S.MAX_FRAME, S.MAX_FRAME + 1, 48, 49, 63, 64,
            65_536, 65_537]
FUZZ = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow],
                database=None)


def mutate(rng: random.Random, data: bytes, length_fields: list[tuple[int, int]]) -> bytes:
    v = bytearray(data)
    for _ in range(rng.randint(1, 4)):
        op = rng.randrange(9)
        if op == 0 and v:
            v[rng.randrange(len(v))] ^= 1 << rng.randrange(8)
        elif op == 1 and v:
            v[rng.randrange(len(v))] = rng.randrange(256)
        elif op == 2:
            del v[rng.randrange(len(v) + 1):]
        elif op == 3:
            at = rng.randrange(len(v) + 1)
            v[at:at] = rng.randbytes(rng.randint(1, 16))
        elif op == 4 and v:
            at = rng.randrange(len(v))
            del v[at:at + rng.randint(1, 32)]
        elif op == 5 and v and len(v) < 8192:
            at = rng.randrange(len(v))
            chunk = v[at:at + rng.randint(1, 64)]
            at2 = rng.randrange(len(v) + 1)
            v[at2:at2] = chunk
        elif op in (6, 7):
            value = rng.choice(EXTREMES) + (rng.randrange(3) if rng.randrange(4) == 0 else 0)
            if length_fields and rng.randrange(4):
                at, width = rng.choice(length_fields)
            elif v:
                at, width = rng.randrange(len(v)), rng.choice((1, 2, 4, 8))
            else:
                continue
            for i in range(width):
                if at + i < len(v):
                    v[at + i] = (value >> (8 * i)) & 0xFF
        else:  # arbitrary bytes
            v = bytearray(rng.randbytes(rng.randrange(64)))
    return bytes(v)


# -- HELLO ---------------------------------------------------------------------------------------------------
ident = st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,20}", fullmatch=True)
namespaces = st.from_regex(r"[A-Za-z0-9_-]{1,48}", fullmatch=True)


@st.composite
def hellos(draw) -> dict:
    role = draw(st.sampled_from([1, 2]))
    sessions = draw(st.sampled_from([1, 2]) if role == 1 else st.sampled_from([1, 2, 3]))
    mirror = bool(sessions & 1)
    ns = draw(namespaces) if mirror else draw(st.one_of(st.just(""), namespaces))
    names = draw(st.lists(ident, max_size=4, unique=True))
    return {"version": S.PROTOCOL_VERSION, "role": role, "sessions": sessions,
            "nonce": draw(st.binary(min_size=32, max_size=32)),
            "kx_public": draw(st.binary(min_size=32, max_size=32)),
            "bus_epoch": draw(st.integers(0, 2**64 - 1)), "namespace": ns,
            "channels": [(n, draw(st.binary(max_size=200))) for n in names]}


def hello_length_fields(h: dict) -> list[tuple[int, int]]:
    at = 8 + 2 + 1 + 1 + 32 + 32 + 8
    out = [(8, 2), (10, 1), (11, 1), (at, 2)]
    at += 2 + len(h["namespace"])
    out.append((at, 2))
    at += 2
    for name, text in h["channels"]:
        out.append((at, 2))
        at += 2 + len(name)
        out.append((at, 4))
        at += 4 + len(text)
    return out


def test_hello_parser() -> None:
    fed = [0]
    outcomes: dict[str, int] = {}

    @FUZZ
    @given(hellos(), st.integers(0, 2**32 - 1))
    def run(h: dict, seed: int) -> None:
        rng = random.Random(seed)  # the mutations: many cheap draws, from one drawn seed
        wire = S.encode_hello(h)
        parsed = S.parse_hello(wire)
        assert parsed["status"] == "ok" and parsed["error"] == ""
        assert parsed["hello"] == h  # the round trip
        lengths = hello_length_fields(h)
        for _ in range(MUTATIONS_PER_EXAMPLE):
            m = mutate(rng, wire, lengths)
            p = S.parse_hello(m)
            assert p["status"] in ("ok", "malformed", "version")
            assert (p["status"] == "ok") == (p["error"] == "") == (p["hello"] is not None)
            outcomes[p["status"]] = outcomes.get(p["status"], 0) + 1
            if p["status"] == "ok":
                assert S.encode_hello(p["hello"]) == m  # canonical: parse then encode is the identity
            else:
                assert p["error"].startswith(("malformed HELLO: ", "protocol version "))
        fed[0] += 1 + MUTATIONS_PER_EXAMPLE

    run()
    assert fed[0] >= EXAMPLES * MUTATIONS_PER_EXAMPLE
    assert outcomes.get("ok", 0) > 0 and outcomes.get("malformed", 0) > 0 and outcomes.get("version", 0) > 0


# -- messages ----------------------------------------------------------------------------------------------
u16, u64, i64 = st.integers(0, 0xFFFF), st.integers(0, 2**64 - 1), st.integers(-(2**63), 2**63 - 1)


@st.composite
def messages(draw) -> bytes:
    kind = draw(st.sampled_from(["data", "ack", "resume", "ping", "pong", "control", "control_error",
                                 "control_end"]))
    if kind == "data":
        size = draw(st.integers(1, 48))
        count = draw(st.integers(1, 6))
        records = [draw(st.binary(min_size=size, max_size=size)) for _ in range(count)]
        return S.encode_data(draw(u16), draw(st.sampled_from([1, 2])), draw(u64), records,
                             [draw(i64) for _ in range(count)])
    if kind in ("ack", "resume"):
        return S.encode_seq(kind, draw(u16), draw(u64))
    if kind == "ping":
        return S.encode_ping(draw(i64))
    if kind == "pong":
        return S.encode_pong(draw(i64), draw(i64))
    if kind == "control":
        return S.encode_control(kind, draw(st.binary(min_size=1, max_size=300)))
    return S.encode_control(kind, draw(st.binary(max_size=100)) if kind == "control_error" else b"")


def encode_message(d: dict) -> bytes:
    t = d["type"]
    if t == "data":
        return S.encode_data(d["channel"], d["kind"], d["first_seq"], d["records"], d["t_ns"])
    if t in ("ack", "resume"):
        return S.encode_seq(t, d["channel"], d["seq"])
    if t == "ping":
        return S.encode_ping(d["t_send"])
    if t == "pong":
        return S.encode_pong(d["t_send"], d["t_peer"])
    return S.encode_control(t, d.get("payload", b""))


MESSAGE_STATUSES = {"ok", "truncated message", "unknown message type",
                    "message length does not match its contents", "record count or size out of range"}


def test_message_parser() -> None:
    fed = [0]
    outcomes: dict[str, int] = {}

    @FUZZ
    @given(messages(), st.integers(0, 2**32 - 1))
    def run(msg: bytes, seed: int) -> None:
        rng = random.Random(seed)  # the mutations: many cheap draws, from one drawn seed
        parsed = S.parse_message(msg)
        assert parsed["status"] == "ok"
        assert encode_message(parsed) == msg  # the round trip
        lengths = [(0, 1), (1, 2), (3, 1), (12, 4), (16, 4)] if parsed["type"] == "data" else [(0, 1)]
        for _ in range(MUTATIONS_PER_EXAMPLE):
            m = mutate(rng, msg, lengths)
            p = S.parse_message(m)
            assert p["status"] in MESSAGE_STATUSES
            outcomes[p["status"]] = outcomes.get(p["status"], 0) + 1
            if p["status"] == "ok":
                assert encode_message(p) == m
        fed[0] += 1 + MUTATIONS_PER_EXAMPLE

    run()
    assert fed[0] >= EXAMPLES * MUTATIONS_PER_EXAMPLE
    assert outcomes.keys() == MESSAGE_STATUSES  # every status was reached


# -- the frame reader --------------------------------------------------------------------------------------
def test_frame_reader() -> None:
    fed = [0]
    outcomes: dict[str, int] = {}

    @FUZZ
    @given(st.lists(st.binary(min_size=0, max_size=300), min_size=1, max_size=6),
           st.integers(0, 2**32 - 1))
    def run(payloads: list[bytes], seed: int) -> None:
        rng = random.Random(seed)  # the mutations: many cheap draws, from one drawn seed
        allow_empty = any(len(p) == 0 for p in payloads)
        stream = S.encode_frames(payloads)
        got = S.parse_frame_stream(stream, S.MAX_FRAME, allow_empty, rng.randint(0, 50))
        assert got["status"] == "ok" and got["frames"] == payloads and not got["truncated"]
        lengths, at = [], 0
        for p in payloads:
            lengths.append((at, 4))
            at += 4 + len(p)
        for _ in range(MUTATIONS_PER_EXAMPLE):
            m = mutate(rng, stream, lengths)
            max_frame = 64 if rng.randrange(8) == 0 else S.MAX_FRAME
            r = S.parse_frame_stream(m, max_frame, rng.randrange(2) == 0, rng.randint(0, 40))
            assert r["status"] in ("ok", "oversized", "empty")
            outcomes[r["status"]] = outcomes.get(r["status"], 0) + 1
            assert (r["status"] == "ok") == (r["error"] == "")
            assert all(len(f) <= max_frame for f in r["frames"])
            again = S.encode_frames(r["frames"])
            assert m.startswith(again)
            if r["status"] == "ok":
                assert (again == m) == (not r["truncated"])
        fed[0] += 1 + MUTATIONS_PER_EXAMPLE

    run()
    assert fed[0] >= EXAMPLES * MUTATIONS_PER_EXAMPLE
    assert outcomes.keys() == {"ok", "oversized", "empty"}
