"""The PC link's protocol (firmware/link/protocol.py, docs/link.md): every
message round-trips; every malformed, oversized, unknown or out-of-range
frame is refused with a ProtocolError that names the problem, never another
exception; a byte stream is cut into frames whatever its chunking."""

import math
import struct
import zlib

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from firmware.link import protocol as P

def _settings(n):
    return settings(max_examples=n, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


# strategies from the message table itself: nothing about a message is typed here
def _number(f, kind):
    if kind in P._UMAX:
        lo = int(f.lo) if f.lo is not None else 0
        hi = int(f.hi) if f.hi is not None else P._UMAX[kind]
        return st.integers(lo, hi)
    lo = f.lo if f.lo is not None else (-3e38 if kind == "f32" else -1e300)
    hi = f.hi if f.hi is not None else (3e38 if kind == "f32" else 1e300)
    s = st.floats(lo, hi, allow_nan=False, allow_infinity=False, width=32 if kind == "f32" else 64)
    return s


def _value(f):
    if f.kind in P._FIXED:
        return _number(f, f.kind)
    if f.kind == "str":
        return st.text(max_size=f.size // 4)
    if f.kind == "f64s":
        return st.lists(_number(f, "f64"), min_size=1, max_size=min(f.size, 8)).map(tuple)
    return st.lists(_record(f.items), max_size=min(f.size, 4))


def _record(fields):
    return st.fixed_dictionaries({f.name: _value(f) for f in fields})


MESSAGE = st.sampled_from(sorted(P.MESSAGES.values(), key=lambda m: m.code)).flatmap(
    lambda m: st.tuples(st.just(m), st.integers(0, 0xFFFF), _record(m.fields)))


@_settings(500)
@given(MESSAGE)
def test_every_message_round_trips(msg):
    m, seq, fields = msg
    frame = P.encode(m.name, seq, **fields)
    assert len(frame) <= P.MAX_FRAME
    got = P.decode(frame, sender=m.sender)
    assert (got.name, got.seq) == (m.name, seq)
    assert P.encode(m.name, seq, **got.fields) == frame      # the same bytes again


def _refused_or_valid(data):
    try:
        P.decode(data)
    except P.ProtocolError as e:
        assert str(e) and e.code in P.ERRORS
        return False
    return True


@_settings(1_000)
@given(st.binary(max_size=1100))
def test_random_bytes_are_refused_cleanly(data):
    _refused_or_valid(data)


CODES = st.one_of(st.sampled_from(sorted(P.MESSAGES)), st.integers(0, 255))


@_settings(250)
@given(st.lists(st.tuples(CODES, st.binary(max_size=96)), min_size=40, max_size=40))
def test_fuzzed_frames_are_refused_cleanly(batch):
    # 250 x 40 = 10,000 frames, well-framed (magic, version, length and CRC
    # right) so that each reaches its message's own checks: a random type and
    # random payload bytes (batched: hypothesis's cost is per example)
    for code, payload in batch:
        _refused_or_valid(_frame(code, payload))


@_settings(500)
@given(MESSAGE, st.data())
def test_mutated_frames_are_refused_cleanly(msg, data):
    # a valid frame with bytes flipped, cut or added, the CRC recomputed half of
    # the time so that the payload's own checks are reached
    m, seq, fields = msg
    _refused_or_valid(mutate(P.encode(m.name, seq, **fields), data))


def mutate(frame: bytes, data) -> bytes:
    """``frame`` with 1..4 bytes flipped, cut or added (drawn from ``data``),
    its length field and CRC made right again half of the time."""
    frame = bytearray(frame)
    for _ in range(data.draw(st.integers(1, 4))):
        op = data.draw(st.sampled_from(("flip", "cut", "add")))
        i = data.draw(st.integers(0, len(frame) - 1))
        if op == "flip":
            frame[i] ^= data.draw(st.integers(1, 255))
        elif op == "cut" and len(frame) > 1:
            del frame[i]
        else:
            frame.insert(i, data.draw(st.integers(0, 255)))
    if data.draw(st.booleans()) and len(frame) >= P.HEADER + 4:
        body = bytes(frame[:-4])
        struct.pack_into(">H", frame, 6, max(0, min(0xFFFF, len(body) - P.HEADER)))
        frame[-4:] = struct.pack(">I", zlib.crc32(bytes(frame[:-4])))
    return bytes(frame)


def _frame(code, payload, *, version=P.PROTOCOL_VERSION, seq=3):
    head = struct.pack(">2sBBHH", P.MAGIC, version, code, seq, len(payload)) + payload
    return head + struct.pack(">I", zlib.crc32(head))


@pytest.mark.parametrize("frame, code, words", [
    (b"OS\x01", "frame", "at least 12"),
    (b"X" * 1025, "frame", "at most 1024"),
    (b"XY" + P.encode("start")[2:], "frame", "magic"),
    (P.encode("start")[:-1] + b"\x00", "frame", "CRC"),
    (_frame(0x05, b"", version=2), "version", "version 2"),
    (_frame(0x42, b""), "type", "unknown message type 0x42"),
    (_frame(0x02, struct.pack(">dddd", -1.0, 0, 0, 0)), "field", "r = -1.0"),
    (_frame(0x02, struct.pack(">dddd", 1.0, math.nan, 0, 0)), "field", "phi = nan"),
    (_frame(0x02, struct.pack(">ddd", 1.0, 0, 0)), "field", "hold: payload ends 8 bytes short"),
    (_frame(0x05, b"\x00"), "field", "1 bytes after the last field"),
    (_frame(0x01, b"\x01\x02\xff\xfe\x00"), "field", "token: not valid UTF-8"),
    (_frame(0x04, struct.pack(">H", 65)), "field", "points: 65 records, at most 64"),
    (_frame(0x08, struct.pack(">HI", 1001, 0)), "field", "rate_hz = 1001"),
])
def test_each_refusal_names_the_problem(frame, code, words):
    with pytest.raises(P.ProtocolError) as e:
        P.decode(frame)
    assert e.value.code == code and words in str(e.value)


def test_a_side_accepts_only_what_the_other_sends():
    with pytest.raises(P.ProtocolError, match="sent by the robot, not the pc"):
        P.decode(P.encode("ack", 1), sender="pc")
    assert P.decode(P.encode("start", 9), sender="pc").seq == 9


def test_encode_refuses_what_decode_would():
    with pytest.raises(P.ProtocolError, match="^hold: missing$"):
        P.encode("set_goal", r=1.0, phi=0.0, theta=0.0)
    with pytest.raises(P.ProtocolError, match="^speed: unknown field"):
        P.encode("set_goal", r=1.0, phi=0.0, theta=0.0, hold=0.0, speed=2)
    with pytest.raises(P.ProtocolError, match=r"points\[1\].r = inf"):
        P.encode("load_waypoints", points=[dict(r=1, phi=0, theta=0, hold=0),
                                           dict(r=math.inf, phi=0, theta=0, hold=0)])
    with pytest.raises(P.ProtocolError, match="seq = 70000"):
        P.encode("start", 70_000)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.lists(MESSAGE, min_size=1, max_size=6), st.data())
def test_a_stream_is_cut_into_its_frames_whatever_the_chunks(msgs, data):
    frames = [P.encode(m.name, seq, **f) for m, seq, f in msgs]
    stream = b"".join(frames)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=8)))
    buf, got = bytearray(), []
    for a, b in zip([0] + cuts, cuts + [len(stream)]):
        buf += stream[a:b]
        got += list(P.split(buf))
    assert got == frames and not buf


def test_a_stream_out_of_step_is_refused_before_its_bytes_arrive():
    buf = bytearray(struct.pack(">2sBBHH", P.MAGIC, 1, 5, 0, 5000))
    with pytest.raises(P.ProtocolError, match="payload of 5000 bytes"):
        list(P.split(buf))
    assert not buf


def test_gains_are_checked_as_the_scenario_checks_them():
    ok = P.decode(P.encode("set_gains", controller="adaptive",
                           gains=[dict(name="lambda_m", value=[40.0])])).fields
    assert P.gains_update(ok) == ("adaptive", {"lambda_m": 40.0})
    for gains, words in (([dict(name="lambda_m", value=[-1.0])], "gains[0].value = [-1.0]"),
                         ([dict(name="nope", value=[1.0])], "gains[0].name = 'nope'")):
        f = P.decode(P.encode("set_gains", controller="adaptive", gains=gains)).fields
        with pytest.raises(P.ProtocolError, match=words.replace("[", r"\[")):
            P.gains_update(f)
    with pytest.raises(P.ProtocolError, match="controller = 'pid'"):
        P.gains_update({"controller": "pid", "gains": []})


def test_the_reference_page_is_the_table():
    from pathlib import Path
    page = (Path(__file__).parent.parent / "docs" / "link.md").read_text(encoding="utf-8")
    start = page.index("<!-- generated: python -m firmware.link.protocol -->\n")
    body = page[start:].split("\n", 1)[1]
    assert body[:body.index("<!-- end generated -->")] == P.markdown(), \
        "docs/link.md is out of date: python -m firmware.link.protocol"
