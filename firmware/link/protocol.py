"""The PC link's protocol, version 1: goals in, telemetry out (docs/link.md).

The paper's SoPC takes its goals from a vision PC over TCP/IP (lwIP under
MicroC/OS-II). This module is both ends of that conversation: the firmware
decodes what the PC sends and encodes its replies and telemetry; the PC
client does the reverse. Every message is declared once, in
:data:`MESSAGES`, and encoded, decoded and validated from that table.

A frame, in network byte order::

    offset  size  field
    0       2     magic b"OS"
    2       1     version (PROTOCOL_VERSION)
    3       1     type (MESSAGES)
    4       2     seq: the sender's number; a reply carries the request's
    6       2     length N of the payload (at most MAX_PAYLOAD)
    8       N     payload: the message's fields in order
    8 + N   4     CRC-32 (IEEE 802.3, zlib.crc32) of bytes 0 .. 8 + N - 1

:func:`decode` checks every byte: a frame that is too short or too long,
has a wrong magic, version, length or CRC, an unknown type, or a field out
of range (or not finite, or not valid UTF-8) raises :class:`ProtocolError`
naming the problem; the firmware answers it with an ``error`` message and
changes nothing. :func:`split` cuts a byte stream (TCP) into frames and
refuses an oversized one before it is buffered.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass
from typing import Any, Iterator

__all__ = ["PROTOCOL_VERSION", "MAGIC", "HEADER", "MAX_FRAME", "MAX_PAYLOAD", "MESSAGES",
           "TRAJECTORIES", "ERRORS", "Field", "Message", "Frame", "ProtocolError", "encode",
           "decode", "split", "message_type", "code_of"]

PROTOCOL_VERSION = 1
MAGIC = b"OS"
_HEAD = struct.Struct(">2sBBHH")
HEADER = _HEAD.size                 # 8
_CRC = struct.Struct(">I")
#: the largest frame (the link core's frame buffers hold one)
MAX_FRAME = 1024
MAX_PAYLOAD = MAX_FRAME - HEADER - _CRC.size

#: error codes of an ``error`` reply
ERRORS = {
    "frame": 1,          # short, long, magic, length, CRC
    "version": 2,        # a protocol version the robot does not speak
    "type": 3,           # unknown message type, or one the robot does not accept
    "field": 4,          # a field out of range, not finite, malformed
    "state": 5,          # not now (e.g. a goal before hello, start without a trajectory)
    "auth": 6,           # hello with a wrong token
}


class ProtocolError(ValueError):
    """A frame or message the protocol refuses: ``code`` (:data:`ERRORS`), the
    offending field (or ``""``) and a message that names it."""

    def __init__(self, code: str, message: str, field: str = "", seq: int = 0) -> None:
        super().__init__(message)
        self.code = code
        self.field = field
        self.seq = seq


# -- fields ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Field:
    """One field of a payload.

    ``kind``: ``u8``, ``u16``, ``u32``, ``u64`` (unsigned), ``f32``, ``f64``
    (finite), ``str`` (u8 length + UTF-8, at most ``size`` bytes), ``f64s``
    (u8 count + that many f64, at most ``size``) or ``list`` (u16 count, at
    most ``size``, of records of ``items``). ``lo``/``hi``: the range of a
    number (inclusive); ``unit`` for the documentation.
    """
    name: str
    kind: str
    lo: float | None = None
    hi: float | None = None
    size: int = 0
    items: tuple = ()
    unit: str = ""
    doc: str = ""


_FIXED = {"u8": struct.Struct(">B"), "u16": struct.Struct(">H"), "u32": struct.Struct(">I"),
          "u64": struct.Struct(">Q"), "f32": struct.Struct(">f"), "f64": struct.Struct(">d")}
_UMAX = {"u8": 0xFF, "u16": 0xFFFF, "u32": 0xFFFF_FFFF, "u64": (1 << 64) - 1}


def _where(path: str, f: Field) -> str:
    return f"{path}.{f.name}" if path else f.name


def _check_number(f: Field, v: Any, where: str) -> Any:
    if f.kind in _UMAX:
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= _UMAX[f.kind]:
            raise ProtocolError("field", f"{where} = {v!r}, expected an integer in "
                                         f"0..{_UMAX[f.kind]}", where)
    else:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ProtocolError("field", f"{where} = {v!r}, expected a finite number", where)
        if f.kind == "f32" and abs(v) > 3.4028234663852886e38:
            raise ProtocolError("field", f"{where} = {v!r}, beyond the float32 range", where)
    if (f.lo is not None and v < f.lo) or (f.hi is not None and v > f.hi):
        rng = (f"in [{f.lo:g}, {f.hi:g}]" if f.lo is not None and f.hi is not None
               else f">= {f.lo:g}" if f.lo is not None else f"<= {f.hi:g}")
        raise ProtocolError("field", f"{where} = {v!r}, expected a value {rng}"
                                     f"{' ' + f.unit if f.unit else ''}", where)
    return v


def _pack(f: Field, v: Any, out: bytearray, where: str) -> None:
    if f.kind in _FIXED:
        out += _FIXED[f.kind].pack(_check_number(f, v, where))
    elif f.kind == "str":
        if not isinstance(v, str):
            raise ProtocolError("field", f"{where} = {v!r}, expected a string", where)
        b = v.encode("utf-8")
        if len(b) > f.size:
            raise ProtocolError("field", f"{where}: {len(b)} bytes, at most {f.size}", where)
        out.append(len(b))
        out += b
    elif f.kind == "f64s":
        vals = list(v) if isinstance(v, (list, tuple)) else None
        if vals is None or not 1 <= len(vals) <= f.size:
            raise ProtocolError("field", f"{where} = {v!r}, expected 1..{f.size} numbers", where)
        out.append(len(vals))
        num = Field(f.name, "f64", f.lo, f.hi, unit=f.unit)
        for i, x in enumerate(vals):
            out += _FIXED["f64"].pack(_check_number(num, x, f"{where}[{i}]"))
    else:                                                       # list
        if not isinstance(v, (list, tuple)) or len(v) > f.size:
            raise ProtocolError("field", f"{where}: expected a list of at most {f.size} "
                                         "records", where)
        out += _FIXED["u16"].pack(len(v))
        for i, rec in enumerate(v):
            _pack_record(f.items, rec, out, f"{where}[{i}]")


def _pack_record(fields: tuple, rec: Any, out: bytearray, path: str) -> None:
    if not isinstance(rec, dict):
        raise ProtocolError("field", f"{path or 'payload'}: expected a record of "
                                     f"{[f.name for f in fields]}, got {rec!r}", path)
    extra = sorted(set(rec) - {f.name for f in fields})
    if extra:
        raise ProtocolError("field", f"{_where(path, Field(extra[0], 'u8'))}: unknown field, "
                                     f"expected one of {[f.name for f in fields]}", extra[0])
    for f in fields:
        if f.name not in rec:
            raise ProtocolError("field", f"{_where(path, f)}: missing", _where(path, f))
        _pack(f, rec[f.name], out, _where(path, f))


class _Reader:
    def __init__(self, data: bytes) -> None:
        self.data, self.pos = data, 0

    def take(self, n: int, where: str) -> bytes:
        if self.pos + n > len(self.data):
            raise ProtocolError("field", f"{where}: payload ends {self.pos + n - len(self.data)} "
                                         "bytes short", where)
        b = self.data[self.pos:self.pos + n]
        self.pos += n
        return b


def _unpack(f: Field, r: _Reader, where: str) -> Any:
    if f.kind in _FIXED:
        s = _FIXED[f.kind]
        return _check_number(f, s.unpack(r.take(s.size, where))[0], where)
    if f.kind == "str":
        n = r.take(1, where)[0]
        if n > f.size:
            raise ProtocolError("field", f"{where}: {n} bytes, at most {f.size}", where)
        try:
            return r.take(n, where).decode("utf-8")
        except UnicodeDecodeError:
            raise ProtocolError("field", f"{where}: not valid UTF-8", where) from None
    if f.kind == "f64s":
        n = r.take(1, where)[0]
        if not 1 <= n <= f.size:
            raise ProtocolError("field", f"{where}: {n} numbers, expected 1..{f.size}", where)
        num = Field(f.name, "f64", f.lo, f.hi, unit=f.unit)
        return tuple(_unpack(num, r, f"{where}[{i}]") for i in range(n))
    n = _FIXED["u16"].unpack(r.take(2, where))[0]
    if n > f.size:
        raise ProtocolError("field", f"{where}: {n} records, at most {f.size}", where)
    return [_unpack_record(f.items, r, f"{where}[{i}]") for i in range(n)]


def _unpack_record(fields: tuple, r: _Reader, path: str) -> dict:
    return {f.name: _unpack(f, r, _where(path, f)) for f in fields}


# -- messages ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Message:
    """A message type: its code, who sends it (``"pc"`` or ``"robot"``), its
    fields, and what it means (docs/link.md is made from these)."""
    code: int
    name: str
    sender: str
    fields: tuple = ()
    doc: str = ""


#: the shipped curves a ``load_trajectory`` names (``kind``), as firmware.trajectory has them
TRAJECTORIES = {1: "limacon", 2: "rose", 3: "archimedes"}

_POSE = (Field("r", "f64", 0.0, 100.0, unit="m", doc="distance to the goal"),
         Field("phi", "f64", -1e4, 1e4, unit="rad", doc="polar angle of the goal"),
         Field("theta", "f64", -1e4, 1e4, unit="rad", doc="heading at the goal"))

#: every message, by type code
MESSAGES: dict[int, Message] = {m.code: m for m in (
    Message(0x01, "hello", "pc", (
        Field("version", "u8", 1, 255, doc="the highest protocol version the PC speaks"),
        Field("token", "str", size=64, doc="the token of --token ('' on loopback)"),
        Field("client", "str", size=32, doc="the client's name, for the log")),
        "Open the session; nothing else is accepted before it."),
    Message(0x02, "set_goal", "pc", _POSE + (
        Field("hold", "f64", 0.0, 1e6, unit="s", doc="how long to hold it (0: until the next)"),),
        "Go to a point goal, as the paper's vision PC sends the configuration."),
    Message(0x03, "load_trajectory", "pc", (
        Field("kind", "u8", 1, len(TRAJECTORIES), doc=str(TRAJECTORIES)),
        Field("a", "f64", -100.0, 100.0, unit="m"),
        Field("b", "f64", -100.0, 100.0, unit="m"),
        Field("k", "f64", 0.0, 100.0, doc="the rose's k (ignored by the others)"),
        Field("phi0", "f64", -1e4, 1e4, unit="rad"),
        Field("phi_rate", "f64", -10.0, 10.0, unit="rad/s"),
        Field("theta", "f64", -1e4, 1e4, unit="rad")),
        "Load a shipped polar curve with its parameters (start with ``start``)."),
    Message(0x04, "load_waypoints", "pc", (
        Field("points", "list", size=64, items=_POSE + (
            Field("hold", "f64", 0.0, 1e6, unit="s"),)),),
        "Load point goals, each held for its time, in order."),
    Message(0x05, "start", "pc", (), "Start the loaded trajectory or waypoints."),
    Message(0x06, "stop", "pc", (), "Stop: the voltages ramp to 0 V, the robot holds."),
    Message(0x07, "set_gains", "pc", (
        Field("controller", "str", size=32, doc="the controller's name"),
        Field("gains", "list", size=16, items=(
            Field("name", "str", size=32), Field("value", "f64s", size=3))),),
        "Set gains of the running controller (checked as the scenario's "
        "[controller.<name>] table checks them)."),
    Message(0x08, "subscribe", "pc", (
        Field("rate_hz", "u16", 0, 1000, unit="Hz", doc="0: stop the telemetry"),
        Field("signals", "u32", doc="bit i: signal i of the robot's telemetry list")),
        "Subscribe to telemetry at a rate, with a set of signals."),
    Message(0x09, "get_status", "pc", (), "Ask for a ``status``."),
    Message(0x81, "hello_reply", "robot", (
        Field("version", "u8", 1, 255, doc="the protocol version of the session"),
        Field("clock_hz", "u32", 1), Field("control_hz", "u16", 1),
        Field("controller", "str", size=32),
        Field("signals", "list", size=32, items=(Field("name", "str", size=24),
                                                 Field("width", "u8", 1, 3)))),
        "The session is open: the robot's clock, control rate, controller and "
        "the telemetry signals it can send (their order is the mask's)."),
    Message(0x82, "ack", "robot", (), "The request of the same ``seq`` was done."),
    Message(0x83, "status", "robot", (
        Field("state", "u8", 0, 4, doc="0 idle, 1 holding a goal, 2 tracking, 3 stopping, "
                                       "4 fault"),
        Field("cycle", "u64"), _POSE[0], _POSE[1], _POSE[2],
        Field("cpu_pct", "f32", 0.0, 100.0)),
        "Where the robot is, by its odometry."),
    Message(0x84, "telemetry", "robot", (
        Field("cycle", "u64", doc="the control period's DAC cycle"),
        Field("values", "f64s", size=255, doc="the subscribed signals in mask order")),
        "One control period's subscribed signals."),
    Message(0xFF, "error", "robot", (
        Field("code", "u8", 1, 255, doc=str(ERRORS)),
        Field("field", "str", size=64), Field("message", "str", size=200)),
        "The request of the same ``seq`` was refused, and changed nothing."),
)}
_BY_NAME = {m.name: m for m in MESSAGES.values()}


def message_type(name: str) -> Message:
    """The message named ``name`` (KeyError names the known ones)."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"no message {name!r}, expected one of {sorted(_BY_NAME)}") from None


def code_of(name: str) -> int:
    return message_type(name).code


@dataclass(frozen=True)
class Frame:
    """A decoded frame: its message's name, sequence number and fields."""
    name: str
    seq: int
    fields: dict


def encode(name: str, seq: int = 0, **fields) -> bytes:
    """The frame of message ``name`` with ``fields`` (ProtocolError if one is
    missing, unknown or out of range, or the frame would be too long)."""
    m = message_type(name)
    if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq <= 0xFFFF:
        raise ProtocolError("field", f"seq = {seq!r}, expected an integer in 0..65535", "seq")
    payload = bytearray()
    _pack_record(m.fields, fields, payload, "")
    if len(payload) > MAX_PAYLOAD:
        raise ProtocolError("frame", f"{name}: payload of {len(payload)} bytes, at most "
                                     f"{MAX_PAYLOAD}")
    head = _HEAD.pack(MAGIC, PROTOCOL_VERSION, m.code, seq, len(payload)) + payload
    return bytes(head) + _CRC.pack(zlib.crc32(head))


def decode(frame: bytes, *, sender: str | None = None) -> Frame:
    """The message of one whole frame; ``sender`` (``"pc"``/``"robot"``): accept
    only what that side sends. ProtocolError names what is wrong."""
    n = len(frame)
    if n < HEADER + _CRC.size:
        raise ProtocolError("frame", f"frame of {n} bytes, at least {HEADER + _CRC.size}")
    if n > MAX_FRAME:
        raise ProtocolError("frame", f"frame of {n} bytes, at most {MAX_FRAME}")
    magic, version, code, seq, length = _HEAD.unpack_from(frame)
    if magic != MAGIC:
        raise ProtocolError("frame", f"magic {magic!r}, expected {MAGIC!r}", seq=seq)
    if n != HEADER + length + _CRC.size:
        raise ProtocolError("frame", f"length field {length}, but the frame holds "
                                     f"{n - HEADER - _CRC.size} payload bytes", seq=seq)
    if _CRC.unpack_from(frame, n - _CRC.size)[0] != zlib.crc32(frame[:n - _CRC.size]):
        raise ProtocolError("frame", "CRC mismatch", seq=seq)
    if version != PROTOCOL_VERSION:
        raise ProtocolError("version", f"protocol version {version}, this end speaks "
                                       f"{PROTOCOL_VERSION}", seq=seq)
    m = MESSAGES.get(code)
    if m is None or (sender is not None and m.sender != sender):
        what = f"unknown message type 0x{code:02X}" if m is None else \
            f"message {m.name!r} (0x{code:02X}) is sent by the {m.sender}, not the {sender}"
        raise ProtocolError("type", what, seq=seq)
    r = _Reader(frame[HEADER:n - _CRC.size])
    try:
        fields = _unpack_record(m.fields, r, "")
    except ProtocolError as e:
        e.seq = seq
        raise
    if r.pos != len(r.data):
        raise ProtocolError("field", f"{m.name}: {len(r.data) - r.pos} bytes after the last "
                                     "field", seq=seq)
    return Frame(m.name, seq, fields)


def split(buffer: bytearray) -> Iterator[bytes]:
    """Take the whole frames off the front of a stream ``buffer`` (in place).

    A partial frame stays for the next call. Raises ProtocolError (and
    empties the buffer: the stream cannot be resynchronised) on a wrong
    magic or a length field beyond MAX_PAYLOAD, before waiting for its bytes.
    """
    while len(buffer) >= HEADER:
        magic, _v, _t, seq, length = _HEAD.unpack_from(buffer)
        if magic != MAGIC or length > MAX_PAYLOAD:
            buffer.clear()
            why = f"magic {magic!r}" if magic != MAGIC else \
                f"a payload of {length} bytes (at most {MAX_PAYLOAD})"
            raise ProtocolError("frame", f"stream out of step: {why}", seq=seq)
        n = HEADER + length + _CRC.size
        if len(buffer) < n:
            return
        frame = bytes(buffer[:n])
        del buffer[:n]
        yield frame


def gains_update(fields: dict) -> tuple[str, dict]:
    """A decoded ``set_gains`` checked as the scenario's ``[controller.<name>]``
    table is (the controller's own gains dataclass and its checks,
    :mod:`firmware.control.params`): ``(controller, {gain: value})``. Only
    numeric gains can be set over the link (a number, or 3 for a vector)."""
    from firmware.control.params import BOOL, BOUNDS, CHOICE
    from firmware.control import REGISTRY
    import dataclasses

    name = fields["controller"]
    spec = REGISTRY.get(name)
    if spec is None:
        raise ProtocolError("field", f"controller = {name!r}, expected one of "
                                     f"{sorted(REGISTRY)}", "controller")
    checks = {f.name: f.metadata["check"] for f in dataclasses.fields(spec.gains)}
    out = {}
    for i, g in enumerate(fields["gains"]):
        where = f"gains[{i}]"
        chk = checks.get(g["name"])
        if chk is None:
            raise ProtocolError("field", f"{where}.name = {g['name']!r}, expected a gain of "
                                         f"{name}: {sorted(checks)}", f"{where}.name")
        if chk.kind in (BOOL, BOUNDS, CHOICE):
            raise ProtocolError("field", f"{where}.name = {g['name']!r}: a {chk.kind} gain, "
                                         "set it in the scenario file", f"{where}.name")
        v = g["value"]
        try:
            out[g["name"]] = chk.convert(v[0] if len(v) == 1 else v)
        except ValueError as e:
            raise ProtocolError("field", f"{where}.value = {list(v)!r}, expected {e}",
                                f"{where}.value") from None
    return name, out


# -- the reference -----------------------------------------------------------------------

_KIND_TEXT = {"u8": "u8", "u16": "u16", "u32": "u32", "u64": "u64", "f32": "f32 (finite)",
              "f64": "f64 (finite)"}


def _field_rows(fields: tuple, prefix: str = "") -> list[str]:
    rows = []
    for f in fields:
        if f.kind == "str":
            kind = f"string, ≤ {f.size} bytes UTF-8 (u8 length first)"
        elif f.kind == "f64s":
            kind = f"1..{f.size} × f64 (u8 count first)"
        elif f.kind == "list":
            kind = f"≤ {f.size} records (u16 count first) of:"
        else:
            kind = _KIND_TEXT[f.kind]
        rng = "" if f.lo is None and f.hi is None else \
            f"{'' if f.lo is None else f'{f.lo:g}'} .. {'' if f.hi is None else f'{f.hi:g}'}"
        rows.append(f"| `{prefix}{f.name}` | {kind} | {rng} | {f.unit} | {f.doc} |")
        if f.kind == "list":
            rows += _field_rows(f.items, prefix + f.name + "[]. ")
    return rows


def markdown() -> str:
    """The message reference of docs/link.md, from :data:`MESSAGES`."""
    out = []
    for m in sorted(MESSAGES.values(), key=lambda m: m.code):
        out += [f"### `{m.name}` (0x{m.code:02X}, from the {m.sender})", "", m.doc, ""]
        if m.fields:
            out += ["| field | encoding | range | unit | meaning |", "|---|---|---|---|---|"]
            out += _field_rows(m.fields) + [""]
        else:
            out += ["No payload.", ""]
    out += ["Error codes of `error`: " + ", ".join(f"{v} `{k}`" for k, v in ERRORS.items())
            + ".", ""]
    return "\n".join(out)


if __name__ == "__main__":
    print(markdown(), end="")
