"""Serial bus backend: the firmware's :class:`firmware.hal.Bus` over a UART to a board.

The FPGA side is ``hdl.uart_bridge.UARTBridge``; both ends take the frame
format, CRC and status codes from the pure protocol module
:mod:`hdl.spec.uart_protocol` (documented in ``docs/fpga.md``)::

    from firmware.serial_bus import SerialBus
    bus = SerialBus.open("/dev/ttyUSB1", baudrate=1_000_000)
    hal = HAL(bus, hdl.spec.soc.memory_map(config))   # the firmware runs unchanged

``read32``/``write32`` return the Avalon ``response`` (OKAY, SLVERR,
DECODEERROR) as every Bus backend does; the HAL turns a non-OKAY response
into ``BusError``. Link failures raise the exceptions below, after
``retries`` further attempts where a retry is safe.

Retry rules: a request the bridge rejected (CRC, TIMEOUT, FRAMING reply) was
certainly not executed and is always retried. When the reply is lost or
corrupted the outcome is unknown: reads are retried (reads of these IP cores
have no side effects), writes only with ``retry_unsure_writes=True``
(they are idempotent for every register of this SoPC except that a repeated
write to a W1C or command register acts twice).
"""

from __future__ import annotations

from hdl.spec.uart_protocol import (REP_SYNC, REPLY_HEADER_LEN, REPLY_LEN, READ_REPLY_LEN,
                                    STATUS_RESERVED, Status, crc8, parse_status, request_bytes,
                                    MAX_OUTSTANDING)

__all__ = ["SerialBus", "SerialBusError", "SerialTimeout", "ReplyCRCError", "BridgeError",
           "ReplyError"]

_FRAME_GARBAGE_LIMIT = 64


class SerialBusError(IOError):
    """Base class of the serial link's errors."""


class SerialTimeout(SerialBusError, TimeoutError):
    """No complete reply within the timeout."""


class ReplyCRCError(SerialBusError):
    """A reply arrived with a wrong CRC."""


class ReplyError(SerialBusError):
    """A reply was malformed (wrong tag, impossible status, no sync byte)."""


class BridgeError(SerialBusError):
    """The bridge rejected the request (``code`` is a :class:`hdl.spec.uart_protocol.Status`)."""

    def __init__(self, code, op, address):
        self.code = Status(code)
        self.op = op
        self.address = address
        super().__init__(f"bridge rejected {op} at {address:#06x}: {self.code.name}")


class _Unsure(Exception):
    """Internal: the request may or may not have executed."""

    def __init__(self, error):
        self.error = error


class SerialBus:
    """A :class:`firmware.hal.Bus` that speaks the UART bridge's protocol.

    Parameters
    ----------
    port
        A pyserial-like object: ``write(bytes)``, ``read(n)`` (returns up to
        ``n`` bytes within ``port.timeout``), ``reset_input_buffer()``.
    timeout : float
        Seconds each ``read`` may wait (set on the port); the bridge's frame
        timeout must be shorter, so that an error reply comes back in time.
    retries : int
        Further attempts after a failed one (see the module docstring).
    retry_unsure_writes : bool
        Also retry writes whose reply was lost.
    addr_width : int
        Byte-address width of the bridge's host port.
    """

    def __init__(self, port, *, timeout=0.1, retries=2, retry_unsure_writes=False,
                 addr_width=16):
        if not isinstance(retries, int) or retries < 0:
            raise ValueError(f"retries must be a non-negative integer, not {retries!r}")
        if not (isinstance(timeout, (int, float)) and timeout > 0):
            raise ValueError(f"timeout must be a positive number of seconds, not {timeout!r}")
        self.port = port
        self.port.timeout = timeout
        self.timeout = timeout
        self.retries = retries
        self.retry_unsure_writes = retry_unsure_writes
        self.addr_width = addr_width
        self._tag = 0
        #: counters: transactions, retries, and errors seen by kind
        self.stats = {"transactions": 0, "retries": 0, "bridge_errors": 0, "timeouts": 0,
                      "crc_errors": 0, "reply_errors": 0}

    @classmethod
    def open(cls, url, *, baudrate=1_000_000, **kwargs):
        """Open a serial port by name or pyserial URL (``"/dev/ttyUSB1"``, ``"loop://"``)."""
        import serial
        port = serial.serial_for_url(url, baudrate=baudrate, bytesize=8, parity="N",
                                     stopbits=1, timeout=kwargs.get("timeout", 0.1))
        return cls(port, **kwargs)

    def close(self):
        self.port.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- the Bus protocol ----------------------------------------------------------
    def read32(self, address: int) -> tuple[int, int]:
        self._check_address(address)
        return self._transact("read", address, 0, 0xF)

    def write32(self, address: int, data: int, byteenable: int = 0xF) -> int:
        self._check_address(address)
        if not isinstance(data, int) or not 0 <= data < (1 << 32):
            raise ValueError(f"write32: data {data!r} does not fit in 32 bits")
        if not isinstance(byteenable, int) or not 0 < byteenable <= 0xF:
            raise ValueError(f"write32: byteenable {byteenable!r} must be in 0x1..0xF")
        return self._transact("write", address, data, byteenable)[1]

    def pipeline(self, ops, *, window=MAX_OUTSTANDING):
        """Run many transfers with up to ``window`` requests in flight.

        ``ops``: ``("read", address)`` or ``("write", address, data[, byteenable])``.
        Returns ``[(data, response), ...]`` (data 0 for writes). No retries: a
        link error raises and the state of later operations is unknown.
        """
        if not isinstance(window, int) or not 1 <= window <= MAX_OUTSTANDING:
            raise ValueError(f"window must be in 1..{MAX_OUTSTANDING}, not {window!r}")
        reqs = []
        for op in ops:
            kind, address = op[0], op[1]
            self._check_address(address)
            if kind == "read":
                reqs.append((kind, address, 0, 0xF))
            elif kind == "write":
                reqs.append((kind, address, op[2], op[3] if len(op) > 3 else 0xF))
            else:
                raise ValueError(f"unknown operation {op!r}")
        results, inflight = [], []
        for req in reqs:
            if len(inflight) == window:
                results.append(self._finish(*inflight.pop(0)))
            inflight.append((*req, self._send(*req)))
        while inflight:
            results.append(self._finish(*inflight.pop(0)))
        return results

    # -- internals -------------------------------------------------------------------
    def _check_address(self, address):
        if not isinstance(address, int) or not 0 <= address < (1 << self.addr_width):
            raise ValueError(f"address {address!r} is outside the {self.addr_width}-bit "
                             f"bus")
        if address % 4:
            raise ValueError(f"address {address:#x} is not 32-bit aligned")

    def _send(self, op, address, data, byteenable):
        self._tag = self._tag % 255 + 1          # 1..255: tag 0 means "unknown" in replies
        self.port.write(request_bytes(op, self._tag, address, data, byteenable))
        self.stats["transactions"] += 1
        return self._tag

    def _finish(self, op, address, data, byteenable, tag):
        try:
            return self._receive(op, address, tag)
        except _Unsure as e:
            raise e.error from None

    def _transact(self, op, address, data, byteenable):
        attempt = 0
        while True:
            tag = self._send(op, address, data, byteenable)
            try:
                return self._receive(op, address, tag)
            except BridgeError as e:
                error, safe = e, e.code in (Status.CRC, Status.TIMEOUT, Status.FRAMING)
            except _Unsure as e:
                error, safe = e.error, op == "read" or self.retry_unsure_writes
            if not safe or attempt >= self.retries:
                raise error
            attempt += 1
            self.stats["retries"] += 1
            self._resync()

    def _resync(self):
        # Let a half-received frame time out in the bridge, then drop stale bytes.
        self.port.read(64)
        self.port.reset_input_buffer()

    def _read_exact(self, n, what, op, address):
        got = self.port.read(n)
        if len(got) < n:
            self.stats["timeouts"] += 1
            raise _Unsure(SerialTimeout(f"{op} at {address:#06x}: no {what} within "
                                        f"{self.timeout:g} s (got {len(got)} of {n} bytes)"))
        return got

    def _receive(self, op, address, tag):
        while True:
            for _ in range(_FRAME_GARBAGE_LIMIT):
                b = self._read_exact(1, "reply", op, address)
                if b[0] == REP_SYNC:
                    break
            else:
                self.stats["reply_errors"] += 1
                raise _Unsure(ReplyError(f"{op} at {address:#06x}: no reply sync byte in "
                                         f"{_FRAME_GARBAGE_LIMIT} bytes"))
            head = b + self._read_exact(REPLY_HEADER_LEN - 1, "reply header", op, address)
            status, rtag = head[1], head[2]
            code, has_data, response = parse_status(status)
            n = (READ_REPLY_LEN if has_data else REPLY_LEN) - REPLY_HEADER_LEN
            rest = self._read_exact(n, "reply body", op, address)
            frame = head + rest
            if crc8(frame[:-1]) != frame[-1]:
                self.stats["crc_errors"] += 1
                raise _Unsure(ReplyCRCError(f"{op} at {address:#06x}: reply CRC "
                                            f"{frame[-1]:#04x}, expected "
                                            f"{crc8(frame[:-1]):#04x} (frame {frame.hex()})"))
            if rtag != tag:
                if code == Status.DONE:
                    continue                 # late reply of an abandoned request: skip it
                # A rejection that arrived for an earlier or garbled frame: skip it too,
                # unless it names no tag (the bridge lost the frame before its tag).
                if rtag != 0:
                    continue
            if code not in {s.value for s in Status} or (status & STATUS_RESERVED):
                self.stats["reply_errors"] += 1
                raise _Unsure(ReplyError(f"{op} at {address:#06x}: impossible status "
                                         f"{status:#04x}"))
            if code != Status.DONE:
                self.stats["bridge_errors"] += 1
                raise BridgeError(code, op, address)
            if bool(has_data) != (op == "read"):
                self.stats["reply_errors"] += 1
                raise _Unsure(ReplyError(f"{op} at {address:#06x}: reply "
                                         f"{'with' if has_data else 'without'} data"))
            value = int.from_bytes(frame[REPLY_HEADER_LEN:-1], "big") if has_data else 0
            return value, response
