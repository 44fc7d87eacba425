"""UART → Avalon-MM bridge: a PC drives the SoPC's host port over a serial line.

Without the Nios II, the SoPC on a board needs a host: this bridge (like
LiteX's UART bridge or Intel's JTAG-to-Avalon master) turns small framed
requests received on a UART into Avalon-MM reads and writes on the SoPC's
``bus`` port, and answers each with the Avalon ``response``, so the Python
firmware (``firmware/serial_bus.py``) runs unchanged against the real FPGA.

Ref: Intel, *Avalon Interface Specifications* (MNL-AVABUSREF) ch. 3 for the
host side; CRC-8 with polynomial x^8 + x^2 + x + 1 (0x07), as in SMBus PEC
(System Management Bus Specification 3.1, § 6.4 "Packet Error Checking").

Line format
-----------
8N1, LSB first, idle high; one bit lasts ``divider`` clock cycles
(``divider = round(clock_hz / baud)``, at least 4). The receiver passes
``rx`` through a 2-flop synchronizer, confirms the start bit at mid-bit (a
glitch shorter than half a bit is ignored) and samples every bit at mid-bit;
a byte whose stop bit reads 0 is a framing error.

Frames (all multi-byte fields big-endian)
-----------------------------------------
Request, PC → FPGA::

    READ   A5 | 01          | TAG | ADDR[15:8] ADDR[7:0] |                 | CRC    6 bytes
    WRITE  A5 | BE<<4 | 02  | TAG | ADDR[15:8] ADDR[7:0] | D[31:24] .. D[7:0] | CRC  10 bytes

Reply, FPGA → PC::

    5A | STATUS | TAG | [D[31:24] .. D[7:0]] | CRC       4 bytes, 8 with data

* ``A5`` / ``5A``: start (sync) bytes; between frames the bridge discards
  every byte until ``A5``.
* ``BE``: the Avalon ``byteenable`` of a write, non-zero. A read's high nibble
  is 0.
* ``TAG``: any byte, echoed in the reply, so the PC can match replies to
  requests and drop a late reply of an abandoned request.
* ``ADDR``: byte address on the SoPC's 16-bit host port, 32-bit aligned.
* ``CRC``: CRC-8, polynomial 0x07, initial value 0, no reflection, no final
  XOR, over every byte of the frame from the sync byte to the one before
  the CRC (Hamming distance 4 at these lengths: any 1, 2 or 3 flipped bits
  and any burst up to 8 bits is detected).
* ``STATUS`` = ``CODE << 4 | DATA << 2 | RESPONSE``:

  ======  ==========  =========================================================
  CODE    name        meaning
  ======  ==========  =========================================================
  0       DONE        the transfer ran; RESPONSE is its Avalon ``response``
                      (0 OKAY, 2 SLVERR, 3 DECODEERROR); DATA=1 on reads (the
                      read data follows, 0 after an error response)
  1       CRC         the request's CRC was wrong: no transfer
  2       COMMAND     unknown command byte (or a write with BE = 0): no
                      transfer, the rest of the frame is discarded
  3       ALIGN       address not 32-bit aligned: no transfer
  4       TIMEOUT     the frame stopped for ``frame_timeout`` cycles before
                      it was complete: no transfer
  5       FRAMING     a byte of the frame had a framing error: no transfer
  ======  ==========  =========================================================

  Error replies (CODE ≠ 0) have RESPONSE = 0 and no data; their TAG is the
  one received, or 0 if the frame ended before it.

A request is executed only when its whole frame arrived with a correct CRC,
so a garbled or truncated frame never causes a stray write; a frame that
stops half-way is dropped after ``frame_timeout`` cycles, so nothing hangs.
The bridge buffers received bytes and reply bytes in two FIFOs, so a PC may
pipeline requests (send the next before the last reply arrived) as long as it
keeps no more than :data:`MAX_OUTSTANDING` requests outstanding.
"""

from __future__ import annotations

from amaranth.hdl import Module, Signal, Cat, Const, Mux
from amaranth.lib import wiring
from amaranth.lib.cdc import FFSynchronizer
from amaranth.lib.fifo import SyncFIFOBuffered
from amaranth.lib.wiring import In, Out

from . import avalon
from .spec.uart_protocol import (REQ_SYNC, REP_SYNC, CMD_READ, CMD_WRITE, CRC_POLY, MIN_DIVIDER,
                                 RX_DEPTH, TX_DEPTH, MAX_OUTSTANDING, Status, crc8,
                                 request_bytes, reply_bytes, divider_for)

__all__ = ["UARTPins", "UARTRx", "UARTTx", "UARTBridge", "Status", "REQ_SYNC", "REP_SYNC",
           "CMD_READ", "CMD_WRITE", "CRC_POLY", "crc8", "divider_for", "MIN_DIVIDER",
           "MAX_OUTSTANDING", "request_bytes", "reply_bytes", "BridgedSoPC", "UARTModel",
           "SimSerial"]

def _check_divider(divider):
    if not isinstance(divider, int) or isinstance(divider, bool) or divider < MIN_DIVIDER:
        raise ValueError(f"divider must be an integer >= {MIN_DIVIDER}, not {divider!r}")


class UARTPins(wiring.Signature):
    """UART pins (the FPGA's view): ``rx`` in, ``tx`` out."""

    def __init__(self):
        super().__init__({"rx": In(1, init=1), "tx": Out(1, init=1)})


class UARTRx(wiring.Component):
    """8N1 receiver with a 2-flop synchronizer and mid-bit sampling.

    Ports: ``rx`` (pin, asynchronous), ``data`` (8), ``valid`` (1-cycle strobe
    with a byte whose stop bit was 1), ``error`` (1-cycle strobe: stop bit 0;
    ``data`` holds the bits received).
    """

    def __init__(self, *, divider):
        _check_divider(divider)
        self.divider = divider
        super().__init__({"rx": In(1, init=1), "data": Out(8), "valid": Out(1),
                          "error": Out(1)})

    def elaborate(self, platform):
        m = Module()
        div = self.divider
        rx = Signal(init=1)
        m.submodules.sync = FFSynchronizer(self.rx, rx, init=1, stages=2)
        count = Signal(range(div))
        bit = Signal(range(8))
        shift = Signal(8)
        m.d.sync += [self.valid.eq(0), self.error.eq(0)]
        m.d.comb += self.data.eq(shift)
        with m.FSM():
            with m.State("IDLE"):
                with m.If(~rx):
                    m.d.sync += count.eq(div // 2 - 1)
                    m.next = "START"
            with m.State("START"):
                with m.If(count != 0):
                    m.d.sync += count.eq(count - 1)
                with m.Elif(rx):                      # shorter than half a bit: a glitch
                    m.next = "IDLE"
                with m.Else():
                    m.d.sync += [count.eq(div - 1), bit.eq(0)]
                    m.next = "DATA"
            with m.State("DATA"):
                with m.If(count != 0):
                    m.d.sync += count.eq(count - 1)
                with m.Else():
                    m.d.sync += [shift.eq(Cat(shift[1:], rx)), count.eq(div - 1),
                                 bit.eq(bit + 1)]
                    with m.If(bit == 7):
                        m.next = "STOP"
            with m.State("STOP"):
                with m.If(count != 0):
                    m.d.sync += count.eq(count - 1)
                with m.Else():
                    m.d.sync += [self.valid.eq(rx), self.error.eq(~rx)]
                    m.next = "IDLE"
        return m


class UARTTx(wiring.Component):
    """8N1 transmitter. A byte is taken when ``valid`` and ``ready`` are both high."""

    def __init__(self, *, divider):
        _check_divider(divider)
        self.divider = divider
        super().__init__({"tx": Out(1, init=1), "data": In(8), "valid": In(1),
                          "ready": Out(1)})

    def elaborate(self, platform):
        m = Module()
        div = self.divider
        shift = Signal(10, init=0x3FF)      # stop bit, data LSB first, start bit (sent first)
        bits = Signal(range(11))
        count = Signal(range(div))
        m.d.comb += [self.tx.eq(shift[0]), self.ready.eq(bits == 0)]
        with m.If(bits == 0):
            with m.If(self.valid):
                m.d.sync += [shift.eq(Cat(Const(0, 1), self.data, Const(1, 1))),
                             bits.eq(10), count.eq(div - 1)]
        with m.Elif(count != 0):
            m.d.sync += count.eq(count - 1)
        with m.Else():
            m.d.sync += [shift.eq(Cat(shift[1:], Const(1, 1))), bits.eq(bits - 1),
                         count.eq(div - 1)]
        return m


def _crc8_next(crc, byte):
    """Combinational CRC-8 update of 8-bit value ``crc`` with ``byte`` (Amaranth)."""
    bits = [crc[i] ^ byte[i] for i in range(8)]        # bits[i]: weight 2**i
    for _ in range(8):
        msb = bits[7]
        shifted = [Const(0, 1)] + bits[:7]
        bits = [shifted[i] ^ msb if (CRC_POLY >> i) & 1 else shifted[i] for i in range(8)]
    return Cat(*bits)


class UARTBridge(wiring.Component):
    """UART-framed requests → Avalon-MM host transfers (protocol: module docstring).

    Parameters
    ----------
    divider : int
        Clock cycles per UART bit (≥ 4); see :func:`divider_for`.
    frame_timeout : int
        Cycles a frame may stall between two bytes before it is dropped with a
        TIMEOUT reply. Default: 32 bit times. A PC whose USB-serial adapter
        splits frames (latency timers) needs more: boards use 10 ms.
    addr_width : int
        Byte-address width of the host port (the SoPC's is 16).

    Ports
    -----
    uart : UARTPins
    bus : avalon.Signature(addr_width) — host side (the bridge initiates)
    overrun : Out(1) — sticky: a received byte was lost (RX FIFO full)
    """

    def __init__(self, *, divider, frame_timeout=None, addr_width=16):
        _check_divider(divider)
        if frame_timeout is None:
            frame_timeout = 32 * divider
        if not isinstance(frame_timeout, int) or frame_timeout < 12 * divider:
            raise ValueError(f"frame_timeout must be an integer >= 12 bit times "
                             f"({12 * divider} cycles), not {frame_timeout!r}")
        if not isinstance(addr_width, int) or not 2 <= addr_width <= 16:
            raise ValueError(f"addr_width must be an integer in 2..16, not {addr_width!r}")
        self.divider = divider
        self.frame_timeout = frame_timeout
        self.addr_width = addr_width
        super().__init__({
            "uart": Out(UARTPins()),
            "bus": Out(avalon.Signature(addr_width=addr_width)),
            "overrun": Out(1),
        })

    def elaborate(self, platform):
        m = Module()
        m.submodules.rx = rx = UARTRx(divider=self.divider)
        m.submodules.tx = tx = UARTTx(divider=self.divider)
        # Bit 8 of an RX FIFO entry flags a framing error, so it stays in order.
        m.submodules.rx_fifo = rx_fifo = SyncFIFOBuffered(width=9, depth=RX_DEPTH)
        m.submodules.tx_fifo = tx_fifo = SyncFIFOBuffered(width=8, depth=TX_DEPTH)
        m.d.comb += [
            rx.rx.eq(self.uart.rx),
            self.uart.tx.eq(tx.tx),
            rx_fifo.w_data.eq(Cat(rx.data, rx.error)),
            rx_fifo.w_en.eq(rx.valid | rx.error),
            tx.data.eq(tx_fifo.r_data),
            tx.valid.eq(tx_fifo.r_rdy),
            tx_fifo.r_en.eq(tx.ready),
        ]
        with m.If((rx.valid | rx.error) & ~rx_fifo.w_rdy):
            m.d.sync += self.overrun.eq(1)

        byte = rx_fifo.r_data[:8]
        ferr = rx_fifo.r_data[8]
        have = rx_fifo.r_rdy
        crc = Signal(8)
        crc_next = _crc8_next(crc, byte)
        cmd = Signal(8)
        tag = Signal(8)
        addr = Signal(16)
        wdata = Signal(32)
        rdata = Signal(32)
        resp = Signal(2)
        code = Signal(3)
        nbytes = Signal(range(5))
        is_write = cmd[:4] == CMD_WRITE
        timer = Signal(range(self.frame_timeout + 1))
        parsing = Signal()

        # Frame timeout: counts while a frame is open and no byte is waiting.
        with m.If(~parsing | have):
            m.d.sync += timer.eq(0)
        with m.Elif(timer != self.frame_timeout):
            m.d.sync += timer.eq(timer + 1)
        timed_out = parsing & ~have & (timer == self.frame_timeout)

        bus = self.bus
        m.d.comb += [
            bus.address.eq(addr[:self.addr_width]),
            bus.writedata.eq(wdata),
            bus.byteenable.eq(Mux(is_write, cmd[4:8], 0xF)),
        ]

        # Reply assembly: bytes pushed into the TX FIFO in order.
        ridx = Signal(range(8))
        rcrc = Signal(8)
        with_data = Signal()
        rlast = Mux(with_data, 7, 3)
        status = Cat(resp, with_data, Const(0, 1), code, Const(0, 1))
        rbyte = Signal(8)
        with m.Switch(ridx):
            with m.Case(0):
                m.d.comb += rbyte.eq(REP_SYNC)
            with m.Case(1):
                m.d.comb += rbyte.eq(status)
            with m.Case(2):
                m.d.comb += rbyte.eq(tag)
            for i in range(4):
                with m.Case(3 + i):
                    m.d.comb += rbyte.eq(Mux(with_data, rdata.word_select(3 - i, 8), rcrc))
            with m.Case(7):
                m.d.comb += rbyte.eq(rcrc)

        def error(c):
            m.d.sync += [code.eq(c), resp.eq(0), with_data.eq(0), ridx.eq(0), rcrc.eq(0)]
            m.next = "REPLY"

        with m.FSM():
            with m.State("HUNT"):
                m.d.comb += rx_fifo.r_en.eq(1)
                with m.If(have & ~ferr & (byte == REQ_SYNC)):
                    m.d.sync += [crc.eq(crc8([REQ_SYNC])), tag.eq(0)]
                    m.next = "CMD"
            with m.State("CMD"):
                m.d.comb += [parsing.eq(1), rx_fifo.r_en.eq(1)]
                with m.If(have):
                    m.d.sync += [crc.eq(crc_next), cmd.eq(byte)]
                    with m.If(ferr):
                        error(Status.FRAMING)
                    with m.Elif((byte == CMD_READ) |
                                ((byte[:4] == CMD_WRITE) & (byte[4:] != 0))):
                        m.next = "TAG"
                    with m.Else():
                        error(Status.COMMAND)
                with m.Elif(timed_out):
                    error(Status.TIMEOUT)
            with m.State("TAG"):
                m.d.comb += [parsing.eq(1), rx_fifo.r_en.eq(1)]
                with m.If(have):
                    m.d.sync += [crc.eq(crc_next), tag.eq(byte)]
                    with m.If(ferr):
                        error(Status.FRAMING)
                    with m.Else():
                        m.next = "ADDR_HI"
                with m.Elif(timed_out):
                    error(Status.TIMEOUT)
            with m.State("ADDR_HI"):
                m.d.comb += [parsing.eq(1), rx_fifo.r_en.eq(1)]
                with m.If(have):
                    m.d.sync += [crc.eq(crc_next), addr[8:].eq(byte)]
                    with m.If(ferr):
                        error(Status.FRAMING)
                    with m.Else():
                        m.next = "ADDR_LO"
                with m.Elif(timed_out):
                    error(Status.TIMEOUT)
            with m.State("ADDR_LO"):
                m.d.comb += [parsing.eq(1), rx_fifo.r_en.eq(1)]
                with m.If(have):
                    m.d.sync += [crc.eq(crc_next), addr[:8].eq(byte), nbytes.eq(0)]
                    with m.If(ferr):
                        error(Status.FRAMING)
                    with m.Elif(is_write):
                        m.next = "DATA"
                    with m.Else():
                        m.next = "CRC"
                with m.Elif(timed_out):
                    error(Status.TIMEOUT)
            with m.State("DATA"):
                m.d.comb += [parsing.eq(1), rx_fifo.r_en.eq(1)]
                with m.If(have):
                    m.d.sync += [crc.eq(crc_next), wdata.eq(Cat(byte, wdata[:24])),
                                 nbytes.eq(nbytes + 1)]
                    with m.If(ferr):
                        error(Status.FRAMING)
                    with m.Elif(nbytes == 3):
                        m.next = "CRC"
                with m.Elif(timed_out):
                    error(Status.TIMEOUT)
            with m.State("CRC"):
                m.d.comb += [parsing.eq(1), rx_fifo.r_en.eq(1)]
                with m.If(have):
                    with m.If(ferr):
                        error(Status.FRAMING)
                    with m.Elif(byte != crc):
                        error(Status.CRC)
                    with m.Elif(addr[:2] != 0):
                        error(Status.ALIGN)
                    with m.Else():
                        m.next = "BUS"
                with m.Elif(timed_out):
                    error(Status.TIMEOUT)
            with m.State("BUS"):
                m.d.comb += [bus.read.eq(~is_write), bus.write.eq(is_write)]
                with m.If(~bus.waitrequest):
                    m.d.sync += [rdata.eq(Mux(is_write, 0, bus.readdata)),
                                 resp.eq(Mux(is_write, 0, bus.response)),
                                 code.eq(Status.DONE), with_data.eq(~is_write), ridx.eq(0),
                                 rcrc.eq(0)]
                    m.next = "REPLY"
            with m.State("REPLY"):
                m.d.comb += [tx_fifo.w_data.eq(rbyte), tx_fifo.w_en.eq(1)]
                with m.If(tx_fifo.w_rdy):
                    m.d.sync += [rcrc.eq(_crc8_next(rcrc, rbyte)), ridx.eq(ridx + 1)]
                    with m.If(ridx == rlast):
                        m.next = "HUNT"
        # A write's response comes with writeresponsevalid in the cycle after
        # it completed: REPLY's first cycle, which sends the sync byte, so the
        # STATUS byte after it has it.
        with m.If(bus.writeresponsevalid):
            m.d.sync += resp.eq(bus.response)
        return m


class BridgedSoPC(wiring.Component):
    """The SoPC with the UART bridge as its host: what a board top instantiates.

    Ports: ``uart`` (UARTPins), ``irq`` and, under the SoPC's own names, the
    SoPC's board pins (``qep``, ``dac``, ...).

    Parameters
    ----------
    config : hdl.sopc.SoPCConfig
    baud : int
        UART rate; the divider is :func:`divider_for` ``(config.clock_hz, baud)``
        unless ``divider`` is given.
    frame_timeout_s : float
        Frame timeout in seconds (default 10 ms, see :class:`UARTBridge`).
    """

    def __init__(self, config=None, *, baud=1_000_000, divider=None, frame_timeout_s=10e-3,
                 frame_timeout=None):
        from .sopc import SoPC, SoPCConfig
        self.config = config or SoPCConfig()
        self.divider = divider if divider is not None else divider_for(self.config.clock_hz,
                                                                        baud)
        if frame_timeout is None:
            frame_timeout = max(12 * self.divider, round(frame_timeout_s * self.config.clock_hz))
        self.baud = self.config.clock_hz / self.divider
        self.sopc = SoPC(self.config)
        self.bridge = UARTBridge(divider=self.divider, frame_timeout=frame_timeout)
        members = {"uart": Out(UARTPins()), "irq": Out(1), "overrun": Out(1)}
        for name, member in self.sopc.signature.members.items():
            if name not in ("bus", "irq"):
                members[name] = member
        super().__init__(members)

    def elaborate(self, platform):
        m = Module()
        m.submodules.sopc = self.sopc
        m.submodules.bridge = self.bridge
        wiring.connect(m, self.bridge.bus, self.sopc.bus)
        wiring.connect(m, wiring.flipped(self.uart), self.bridge.uart)
        m.d.comb += [self.irq.eq(self.sopc.irq), self.overrun.eq(self.bridge.overrun)]
        for name in self.signature.members:
            if name not in ("uart", "irq", "overrun"):
                wiring.connect(m, wiring.flipped(getattr(self, name)), getattr(self.sopc, name))
        return m


# -- simulation models -----------------------------------------------------------------

class UARTModel:
    """Bit-level UART on the far side of the line, for Amaranth-simulator testbenches.

    ``sender`` serialises the items of :attr:`to_fpga` onto ``rx``: an int is a
    byte (8N1), ``("frame_error", byte)`` sends it with a stop bit of 0,
    ``("idle", cycles)`` keeps the line idle, ``("glitch", cycles)`` pulls it
    low for ``cycles``. ``receiver`` deserialises ``tx`` (mid-bit sampling)
    into :attr:`from_fpga`; bytes with a bad stop bit are counted in
    :attr:`framing_errors`.
    """

    def __init__(self, rx, tx, *, divider, clock_hz=50e6):
        _check_divider(divider)
        self.rx, self.tx, self.divider = rx, tx, divider
        self.clock_hz = clock_hz
        from collections import deque
        self.to_fpga = deque()
        self.from_fpga = bytearray()
        self.framing_errors = 0
        #: cycles between two looks at an empty send queue
        self.idle_poll = divider

    def send(self, data):
        self.to_fpga.extend(data)

    async def _wait(self, ctx, cycles):
        # Resume right after the ``cycles``-th clock edge from now with two wake-ups
        # instead of ``cycles`` (the model only acts on edges).
        if cycles > 2:
            await ctx.delay((cycles - 0.5) / self.clock_hz)
            await ctx.tick()
        else:
            for _ in range(cycles):
                await ctx.tick()

    async def sender(self, ctx):
        div = self.divider
        ctx.set(self.rx, 1)
        while True:
            if not self.to_fpga:
                await self._wait(ctx, self.idle_poll)
                continue
            item = self.to_fpga.popleft()
            if isinstance(item, tuple):
                kind, value = item
                if kind == "idle":
                    await self._wait(ctx, value)
                    continue
                if kind == "glitch":
                    ctx.set(self.rx, 0)
                    await self._wait(ctx, value)
                    ctx.set(self.rx, 1)
                    await self._wait(ctx, div)
                    continue
                if kind != "frame_error":
                    raise ValueError(f"unknown UART model item {item!r}")
                byte, stop = value, 0
            else:
                byte, stop = item, 1
            for b in [0, *((byte >> i) & 1 for i in range(8)), stop]:
                ctx.set(self.rx, b)
                await self._wait(ctx, div)
            ctx.set(self.rx, 1)
            if not stop:
                await self._wait(ctx, div)          # let the receiver see idle again

    async def receiver(self, ctx):
        div = self.divider
        while True:
            if ctx.get(self.tx):
                await ctx.negedge(self.tx)
            await self._wait(ctx, div // 2)
            if ctx.get(self.tx):
                continue
            byte = 0
            for i in range(8):
                await self._wait(ctx, div)
                byte |= ctx.get(self.tx) << i
            await self._wait(ctx, div)
            if ctx.get(self.tx):
                self.from_fpga.append(byte)
            else:
                self.framing_errors += 1


class SimSerial:
    """A pyserial-like port whose far end is an Amaranth simulation of bridge + SoPC.

    ``write(data)`` queues bytes on the simulated line; ``read(n)`` runs the
    simulation until ``n`` bytes came back or :attr:`timeout` **simulated**
    seconds passed, as ``serial.Serial.read`` does in wall time. No threads:
    the simulation advances only inside ``read``/``run``, so runs are
    deterministic. ``checker.transfers`` lists every Avalon transfer the
    bridge made (:class:`hdl.avalon.ProtocolChecker`).

    Parameters
    ----------
    design : BridgedSoPC, optional
    divider, frame_timeout, config
        Build a :class:`BridgedSoPC` when ``design`` is not given (default
        8 cycles per bit: fast tests).
    check : bool
        Attach the protocol checker (it costs about as much simulation time
        as the SoPC itself).
    expect_errors : callable
        ``address -> bool``, addresses where an error response is expected.
    """

    def __init__(self, design=None, *, divider=8, frame_timeout=None, timeout=1e-3,
                 check=True, expect_errors=None, config=None, vcd=None):
        from amaranth.sim import Simulator
        self.design = design or BridgedSoPC(config, divider=divider,
                                            frame_timeout=frame_timeout)
        self.clock_hz = self.design.config.clock_hz
        self.divider = self.design.divider
        self.timeout = timeout
        self.baudrate = self.clock_hz / self.divider
        self.line = UARTModel(self.design.uart.rx, self.design.uart.tx, divider=self.divider,
                              clock_hz=self.clock_hz)
        self.sim = Simulator(self.design)
        self.sim.add_clock(1 / self.clock_hz)
        self.sim.add_testbench(self.line.sender, background=True)
        self.sim.add_testbench(self.line.receiver, background=True)
        self.checker = None
        if check:
            self.checker = avalon.ProtocolChecker(self.design.bridge.bus, max_wait=1024,
                                                  expect_errors=expect_errors,
                                                  name="bridge.bus")
            self.sim.add_testbench(self.checker.testbench, background=True)
        self._vcd = self.sim.write_vcd(str(vcd)) if vcd else None
        if self._vcd:
            self._vcd.__enter__()
        self.cycles = 0
        self.is_open = True

    # -- simulated time -------------------------------------------------------
    def run(self, cycles):
        """Advance the simulation by ``cycles`` clock cycles."""
        self.cycles += cycles
        self.sim.run_until(self.cycles / self.clock_hz)

    @property
    def now(self):
        """Simulated time in seconds."""
        return self.cycles / self.clock_hz

    # -- pyserial-like ------------------------------------------------------------
    @property
    def in_waiting(self):
        return len(self.line.from_fpga)

    def write(self, data):
        self.line.send(bytes(data))
        return len(data)

    def flush(self):
        pass

    def read(self, size=1):
        limit = self.cycles + max(1, round((self.timeout or 0) * self.clock_hz))
        step = self.divider * 10
        while len(self.line.from_fpga) < size and self.cycles < limit:
            self.run(min(step, limit - self.cycles))
        out = bytes(self.line.from_fpga[:size])
        del self.line.from_fpga[:size]
        return out

    def reset_input_buffer(self):
        self.line.from_fpga.clear()

    def close(self):
        if self._vcd:
            self._vcd.__exit__(None, None, None)
            self._vcd = None
        self.is_open = False
