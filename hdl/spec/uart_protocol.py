"""The UART bridge's wire protocol as plain data and functions (no Amaranth).

Both ends import it: the RTL bridge (:mod:`hdl.uart_bridge`) and the host
(:mod:`firmware.serial_bus`), so a sync byte, a command, a status code or the
CRC is written down once. Protocol in full (and its guarantees):
``docs/fpga.md``, "The bridge protocol".

Frames (multi-byte fields big-endian), each ending with the CRC-8 of every
byte before it::

    READ request   A5 | 01         | TAG | ADDR_HI ADDR_LO |             | CRC    6 bytes
    WRITE request  A5 | BE<<4 | 02 | TAG | ADDR_HI ADDR_LO | D3 D2 D1 D0 | CRC   10 bytes
    reply          5A | STATUS     | TAG | [D3 D2 D1 D0]                 | CRC    4 / 8 bytes

``STATUS = CODE << 4 | DATA << 2 | RESPONSE`` with ``CODE`` a :class:`Status`,
``DATA`` set when read data follows, ``RESPONSE`` the Avalon ``response``;
bit 3 is always 0.
"""

from __future__ import annotations

import enum

__all__ = ["REQ_SYNC", "REP_SYNC", "CMD_READ", "CMD_WRITE", "CRC_POLY", "MIN_DIVIDER",
           "RX_DEPTH", "TX_DEPTH", "MAX_OUTSTANDING", "READ_REQUEST_LEN", "WRITE_REQUEST_LEN",
           "REPLY_HEADER_LEN", "REPLY_LEN", "READ_REPLY_LEN", "STATUS_CODE_SHIFT",
           "STATUS_DATA", "STATUS_RESERVED", "STATUS_RESPONSE", "Status", "crc8",
           "request_bytes", "reply_bytes", "parse_status", "divider_for"]

REQ_SYNC = 0xA5
REP_SYNC = 0x5A
CMD_READ = 0x01
CMD_WRITE = 0x02
CRC_POLY = 0x07
#: Smallest supported clock cycles per bit.
MIN_DIVIDER = 4
#: FIFO depths (bytes) of the bridge's receive and reply buffers.
RX_DEPTH = 16
TX_DEPTH = 16
#: Requests a host may keep in flight without overrunning the bridge's FIFOs.
MAX_OUTSTANDING = 2

#: Frame lengths in bytes, CRC included.
READ_REQUEST_LEN = 6
WRITE_REQUEST_LEN = 10
#: Sync, status and tag: the bytes of a reply before its data (if any).
REPLY_HEADER_LEN = 3
REPLY_LEN = REPLY_HEADER_LEN + 1
READ_REPLY_LEN = REPLY_HEADER_LEN + 4 + 1

#: Layout of a reply's STATUS byte.
STATUS_CODE_SHIFT = 4
STATUS_DATA = 0x04
STATUS_RESERVED = 0x08
STATUS_RESPONSE = 0x03


class Status(enum.IntEnum):
    """``CODE`` field of a reply's ``STATUS`` byte."""
    DONE = 0
    CRC = 1
    COMMAND = 2
    ALIGN = 3
    TIMEOUT = 4
    FRAMING = 5


def crc8(data, crc=0):
    """CRC-8 (poly 0x07, init ``crc``, no reflection, no final XOR) of ``data`` bytes."""
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ CRC_POLY) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def request_bytes(op, tag, address, data=0, byteenable=0xF):
    """The request frame (``op`` "read" or "write") as bytes, CRC included."""
    if op == "read":
        body = bytes([REQ_SYNC, CMD_READ, tag, address >> 8 & 0xFF, address & 0xFF])
    elif op == "write":
        body = bytes([REQ_SYNC, (byteenable & 0xF) << 4 | CMD_WRITE, tag,
                      address >> 8 & 0xFF, address & 0xFF]) + (data & 0xFFFF_FFFF).to_bytes(4, "big")
    else:
        raise ValueError(f"op must be 'read' or 'write', not {op!r}")
    return body + bytes([crc8(body)])


def reply_bytes(code, tag, response=0, data=None):
    """A reply frame as the bridge sends it (for models and tests)."""
    status = (int(code) << STATUS_CODE_SHIFT | (STATUS_DATA if data is not None else 0)
              | (response & STATUS_RESPONSE))
    body = bytes([REP_SYNC, status, tag]) + (b"" if data is None else data.to_bytes(4, "big"))
    return body + bytes([crc8(body)])


def parse_status(status):
    """A reply's STATUS byte as ``(code, has_data, response)`` (ints; ``code`` may be
    outside :class:`Status` in a corrupted reply, and bit 3 is not checked here)."""
    return status >> STATUS_CODE_SHIFT, bool(status & STATUS_DATA), status & STATUS_RESPONSE


def divider_for(clock_hz, baud, *, tolerance=0.02):
    """Clock cycles per bit for ``baud`` at ``clock_hz``; ``ValueError`` if the
    rate error exceeds ``tolerance`` or the divider is below :data:`MIN_DIVIDER`."""
    if not isinstance(clock_hz, int) or clock_hz <= 0:
        raise ValueError(f"clock_hz must be a positive integer, not {clock_hz!r}")
    if not isinstance(baud, int) or baud <= 0:
        raise ValueError(f"baud must be a positive integer, not {baud!r}")
    div = round(clock_hz / baud)
    if div < MIN_DIVIDER:
        raise ValueError(f"baud {baud} at {clock_hz} Hz needs {clock_hz / baud:.2f} cycles per "
                         f"bit; at least {MIN_DIVIDER} are required")
    err = abs(clock_hz / div - baud) / baud
    if err > tolerance:
        raise ValueError(f"baud {baud} at {clock_hz} Hz: divider {div} gives "
                         f"{clock_hz / div:.0f} baud, {err:.1%} off (limit {tolerance:.0%})")
    return div
