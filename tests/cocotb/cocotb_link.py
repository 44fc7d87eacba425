"""cocotb tests of the link core through its registers on the whole generated
sopc.v: RX frames driven on the stream pins, TX frames watched on them, the
IRQ through the interrupt controller (addresses, fields and the buffer size
from the memory map and the description)."""

import random

import cocotb
from cocotb.triggers import RisingEdge, ReadOnly, ClockCycles

from hdl.sopc import memory_map
from hdl.spec import link as spec

from avalon_bfm import start

MM = memory_map()
LINK = MM["link"]


def mask(reg, field):
    return LINK[reg].field(field).mask


class TB:
    """Clock/reset and the BFM; an RX stream driver and a TX stream monitor
    (every frame seen on the TX pins, with the cycle of its first byte)."""

    def __init__(self, dut):
        self.dut = dut
        self.cycle = 0
        self.tx_frames = []

    async def start(self):
        self.bus = await start(self.dut)
        self.dut.link__rx_valid.value = 0
        self.dut.link__rx_last.value = 0
        self.dut.link__rx_err.value = 0
        self.dut.link__rx_data.value = 0
        cocotb.start_soon(self._tx_monitor())
        return self

    async def _tx_monitor(self):
        dut = self.dut
        current = bytearray()
        while True:
            await RisingEdge(dut.clk)
            await ReadOnly()
            self.cycle += 1
            if str(dut.link__tx_valid.value) == "1":
                current.append(int(dut.link__tx_data.value))
                if str(dut.link__tx_last.value) == "1":
                    self.tx_frames.append(bytes(current))
                    current = bytearray()
            elif int(dut.link__tx_data.value) != 0:
                raise AssertionError(f"cycle {self.cycle}: tx_data "
                                     f"{int(dut.link__tx_data.value):#x} while not valid")

    async def push(self, data, *, err_at=None, gap=0):
        """One frame on the RX stream, a byte per cycle (``gap`` idle cycles after)."""
        dut = self.dut
        for i, b in enumerate(data):
            await RisingEdge(dut.clk)
            dut.link__rx_valid.value = 1
            dut.link__rx_data.value = b
            dut.link__rx_last.value = int(i == len(data) - 1)
            dut.link__rx_err.value = int(i == err_at)
        await RisingEdge(dut.clk)
        dut.link__rx_valid.value = 0
        dut.link__rx_last.value = 0
        dut.link__rx_err.value = 0
        if gap:
            await ClockCycles(dut.clk, gap)

    async def rd(self, reg):
        v = await self.bus.read(LINK.addr(reg))
        if not v.is_resolvable:
            raise AssertionError(f"link.{reg} read {v} (unresolved)")
        return int(v)

    async def wr(self, reg, value):
        await self.bus.write(LINK.addr(reg), value & 0xFFFFFFFF)

    async def read_frame(self):
        n = await self.rd("rx_len")
        out = bytearray()
        for _ in range((n + 3) // 4):
            out += (await self.rd("rx_data")).to_bytes(4, "little")
        await self.wr("rx_ctrl", mask("rx_ctrl", "release"))
        return bytes(out[:n])

    async def send(self, data):
        for k in range(0, len(data), 4):
            await self.wr("tx_data", int.from_bytes(data[k:k + 4].ljust(4, b"\0"), "little"))
        await self.wr("tx_len", len(data))
        await self.wr("tx_ctrl", mask("tx_ctrl", "send"))


@cocotb.test()
async def reset_values(dut):
    tb = await TB(dut).start()
    assert await tb.rd("geometry") == spec.FRAME_BYTES
    for reg in ("status", "rx_len", "tx_len", "flags", "irq_en"):
        assert await tb.rd(reg) == 0, reg


@cocotb.test()
async def rx_frames_and_irq(dut):
    tb = await TB(dut).start()
    rng = random.Random(18)
    await tb.bus.write(MM.addr("intc", "enable"), 1 << LINK.irq)
    await tb.wr("irq_en", mask("irq_en", "rx_frame"))
    for n in (1, 2, 3, 4, 5, 63, spec.FRAME_BYTES):
        data = bytes(rng.randrange(256) for _ in range(n))
        assert str(dut.irq.value) == "0"
        await tb.push(data, gap=2)
        assert str(dut.irq.value) == "1", f"no IRQ after a {n}-byte frame"
        assert await tb.rd("status") == mask("status", "rx_full")
        assert await tb.read_frame() == data
        await tb.wr("flags", mask("flags", "rx_frame"))
    assert await tb.rd("status") == 0


@cocotb.test()
async def rx_overrun_and_errors(dut):
    tb = await TB(dut).start()
    await tb.push(b"kept")
    await tb.push(b"lost", gap=2)                       # the buffer is full
    assert await tb.rd("flags") == mask("flags", "rx_frame") | mask("flags", "rx_overrun")
    assert await tb.read_frame() == b"kept"
    await tb.wr("flags", 0xFFFFFFFF)
    await tb.push(b"bad", err_at=1, gap=2)
    await tb.push(bytes(spec.FRAME_BYTES + 1), gap=2)
    assert await tb.rd("flags") == mask("flags", "rx_error")
    assert await tb.rd("status") == 0                   # nothing held
    await tb.push(b"next", gap=2)
    assert await tb.read_frame() == b"next"


@cocotb.test()
async def tx_frames_and_irq(dut):
    tb = await TB(dut).start()
    rng = random.Random(81)
    await tb.bus.write(MM.addr("intc", "enable"), 1 << LINK.irq)
    await tb.wr("irq_en", mask("irq_en", "tx_done"))
    sent = []
    for n in (1, 4, 7, spec.FRAME_BYTES):
        data = bytes(rng.randrange(256) for _ in range(n))
        await tb.send(data)
        sent.append(data)
        await ClockCycles(dut.clk, n + 4)
        assert str(dut.irq.value) == "1"
        assert await tb.rd("status") == 0
        await tb.wr("flags", mask("flags", "tx_done"))
    assert tb.tx_frames == sent


@cocotb.test()
async def tx_errors(dut):
    tb = await TB(dut).start()
    for length in (0, spec.FRAME_BYTES + 1):
        await tb.wr("tx_len", length)
        await tb.wr("tx_ctrl", mask("tx_ctrl", "send"))
        assert await tb.rd("flags") == mask("flags", "tx_error")
        await tb.wr("flags", mask("flags", "tx_error"))
    data = bytes(range(200))
    await tb.send(data)
    assert await tb.rd("status") == mask("status", "tx_busy")
    await tb.wr("tx_data", 0x12345678)                  # while busy: ignored
    assert await tb.rd("flags") == mask("flags", "tx_error")
    await ClockCycles(dut.clk, 210)
    assert tb.tx_frames == [data]
