"""cocotb tests of the timer, watchdog, interrupt controller and DAC through the
whole generated sopc.v (addresses from the memory map; golden figures from the
Python side)."""

import cocotb
from cocotb.triggers import RisingEdge, FallingEdge, ReadOnly, ClockCycles

from hdl.sopc import memory_map
from hdl.dac import LATCH_NS, MARGIN_NS, zero_code
from hdl.model.dac import BoardLatches
from hdl.watchdog import KICK_KEY, UNLOCK_KEY

from avalon_bfm import start, CLOCK_NS

MM = memory_map()
ZERO = zero_code(True)


class TB:
    """Clock/reset, a cycle counter with a per-cycle trace of the DAC pins and
    irq, the board's two-rank latches on the DAC pins (the golden board model,
    :class:`hdl.model.dac.BoardLatches`), and raw bus writes whose edge is
    known."""

    def __init__(self, dut):
        self.dut = dut
        self.cycle = 0
        self.trace = []         # (cycle, data, le, ldac, irq) after each edge
        self.first_cycles = []  # c: cycle c+1 is the first cycle of a write
        self.board = BoardLatches(channels=3, bipolar=True)
        self.ldac_rises = []    # (cycle, channels whose converter code changed)

    async def start(self):
        self.bus = await start(self.dut)
        cocotb.start_soon(self._monitor())
        return self

    async def _monitor(self):
        dut = self.dut
        while True:
            await RisingEdge(dut.clk)
            await ReadOnly()
            self.cycle += 1
            d, le, ldac = int(dut.dac__data.value), int(dut.dac__le.value), \
                int(dut.dac__ldac.value)
            self.trace.append((self.cycle, d, le, ldac, int(dut.irq.value)))
            if str(dut.bus__write.value) == "1" and str(dut.bus__waitrequest.value) == "1":
                self.first_cycles.append(self.cycle)
            before = self.board.codes
            if self.board.sample(self.cycle, d, le, ldac):
                after = self.board.codes
                self.ldac_rises.append((self.cycle, [c for c in range(3)
                                                     if after[c] != before[c]]))

    async def write_raw(self, addr, data):
        """A write driven by hand; returns the cycle number of its first edge."""
        dut = self.dut
        await ClockCycles(dut.clk, 2)   # let a previous BFM transfer end
        await RisingEdge(dut.clk)
        dut.bus__address.value = addr
        dut.bus__writedata.value = data
        dut.bus__byteenable.value = 0xF
        dut.bus__write.value = 1
        await FallingEdge(dut.clk)      # the monitor has counted the write's edge
        edge = self.cycle
        await RisingEdge(dut.clk)
        dut.bus__write.value = 0
        return edge

    async def rd(self, periph, reg):
        v = await self.bus.read(MM.addr(periph, reg))
        if not v.is_resolvable:
            raise AssertionError(f"{periph}.{reg} read {v} (unresolved) at cycle {self.cycle}")
        return int(v)

    async def wr(self, periph, reg, value):
        await self.bus.write(MM.addr(periph, reg), value & 0xFFFFFFFF)


def runs(seq):
    """Run-length encoding of a sequence."""
    out = []
    for v in seq:
        if out and out[-1][0] == v:
            out[-1][1] += 1
        else:
            out.append([v, 1])
    return [tuple(x) for x in out]


@cocotb.test()
async def dac_strobe_timing(dut):
    tb = await TB(dut).start()
    assert (await tb.rd("dac", "status")) == 0
    tmin = await tb.rd("dac", "timing_min")
    mins = {"setup": tmin & 0xF, "pulse": tmin >> 4 & 0xF, "hold": tmin >> 8 & 0xF,
            "settle": tmin >> 16 & 0xFF}
    for timing in (None, (3, 4, 2, 60), (0, 0, 0, 0)):
        if timing is not None:
            await tb.wr("dac", "timing", timing[0] | timing[1] << 4 | timing[2] << 8 |
                        timing[3] << 16)
            t = {k: max(v, mins[k]) for k, v in zip(mins, timing)}
        else:
            t = dict(mins)
        mark = tb.cycle
        await tb.wr("dac", "ch2", 777)
        dac = dut.dac
        for k in range(120):
            await FallingEdge(dut.clk)
            if not dac.pending.value.is_resolvable:
                raise AssertionError(f"dac pending flags X {k} cycles after the write")
        seg = [(d, le, ldac) for c, d, le, ldac, _ in tb.trace if c > mark]
        code = ZERO + 777
        first = next(i for i, s in enumerate(seg) if s[0] == code)
        got = runs(seg[first:])
        expect = [((code, 0, 0), t["setup"]), ((code, 4, 0), t["pulse"]),
                  ((code, 0, 0), t["hold"] + t["setup"]), ((code, 0, 1), t["pulse"])]
        assert got[:4] == expect, f"timing {timing}: {got[:5]}"
        # datasheet figures in ns
        L = LATCH_NS
        assert t["pulse"] * CLOCK_NS >= max(L["tw_le"], L["tw_cp"]) + MARGIN_NS
        assert (t["setup"] + t["pulse"]) * CLOCK_NS >= L["tsu_le"] + MARGIN_NS
        assert t["hold"] * CLOCK_NS >= L["th_le"] + MARGIN_NS
        assert (t["pulse"] + t["hold"] + t["setup"]) * CLOCK_NS >= \
            L["tpd_le_q"] + L["tsu_cp"] + MARGIN_NS
        # busy ends pulse + settle cycles after LDAC rises
        assert (await tb.rd("dac", "status")) & 1 == 0
        assert (await tb.rd("dac", "out2")) & 0xFFF == code
        await tb.wr("dac", "ch2", 0)
        await ClockCycles(dut.clk, 120)


@cocotb.test()
async def dac_simultaneous_update(dut):
    tb = await TB(dut).start()
    await tb.wr("dac", "ctrl", 1)                      # sim
    for c, v in enumerate((-2048, 5, 3000)):
        await tb.wr("dac", f"ch{c}", v)
    await ClockCycles(dut.clk, 100)
    assert tb.ldac_rises == [] and tb.board.codes == [ZERO] * 3
    status = await tb.rd("dac", "status")
    assert status >> 4 & 7 == 7 and status >> 8 & 7 == 0b100     # pending; ch2 saturated
    await tb.wr("dac", "ctrl", 0b11)                   # sim | update
    await ClockCycles(dut.clk, 100)
    assert len(tb.ldac_rises) == 1 and tb.ldac_rises[0][1] == [0, 1, 2]
    assert tb.board.codes == [0, ZERO + 5, 4095]


@cocotb.test()
async def timer_period_snapshot_irq(dut):
    tb = await TB(dut).start()
    line = 1 << MM["timer"].irq
    await tb.wr("intc", "enable", line)
    await tb.wr("timer", "periodl", 99)
    await tb.wr("timer", "periodh", 0)
    await tb.wr("timer", "control", 0b0111)            # ITO | CONT | START
    acks = 0
    while acks < 12:
        await FallingEdge(dut.clk)
        if int(dut.irq.value):
            await tb.wr("timer", "status", 0)          # ack
            assert (await tb.rd("intc", "pending")) & line == 0
            acks += 1
    irq = [i for _, _, _, _, i in tb.trace]
    rises = [k for k in range(1, len(irq)) if irq[k] and not irq[k - 1]]
    assert len(rises) >= 12
    assert {b - a for a, b in zip(rises, rises[1:])} == {100}
    # coherent snapshot: hold it, read the halves far apart
    await tb.wr("timer", "periodh", 2)                 # stop + reload to 0x20063
    await tb.wr("timer", "control", 0b0110)            # CONT | START
    await ClockCycles(dut.clk, 50)
    await tb.wr("timer", "snapl", 0)
    lo = await tb.rd("timer", "snapl")
    await ClockCycles(dut.clk, 0x70)
    hi = await tb.rd("timer", "snaph")
    snap = hi << 16 | lo
    assert 0x20063 - 200 < snap < 0x20063 - 50 and hi == 2
    await tb.wr("timer", "snaph", 0)
    later = (await tb.rd("timer", "snaph")) << 16 | await tb.rd("timer", "snapl")
    assert snap - later > 0x70


@cocotb.test()
async def watchdog_trips_exactly_and_forces_zero(dut):
    tb = await TB(dut).start()
    wd_line = 1 << MM["watchdog"].irq
    await tb.wr("intc", "enable", wd_line)
    await tb.wr("watchdog", "control", 1)
    await tb.wr("watchdog", "timeout", 300)
    for c, v in enumerate((400, -400, 40)):
        await tb.wr("dac", f"ch{c}", v)
    await ClockCycles(dut.clk, 250)
    assert tb.board.codes == [ZERO + 400, ZERO - 400, ZERO + 40]
    await tb.wr("watchdog", "key", UNLOCK_KEY)
    mark = tb.cycle
    await tb.write_raw(MM.addr("watchdog", "key"), KICK_KEY)
    # the arming edge ends the write's first (waitrequest) cycle
    armed_at = next(c for c in tb.first_cycles if c >= mark) + 1
    # firmware keeps writing the DAC but stops kicking
    while not int(dut.irq.value):
        await tb.wr("dac", "ch0", 2000)
        await FallingEdge(dut.clk)
    rise = next(c for c, *_, irq in tb.trace if c > armed_at and irq)
    assert rise - armed_at == 300
    for _ in range(10):
        await tb.wr("dac", "ch1", 1500)
        await ClockCycles(dut.clk, 20)
    await ClockCycles(dut.clk, 100)
    assert tb.board.codes == [ZERO] * 3
    assert (await tb.rd("watchdog", "status")) == 0b0110          # fault | timeout
    # re-arm needs the sequence; a lone kick does nothing
    await tb.wr("watchdog", "key", KICK_KEY)
    assert (await tb.rd("watchdog", "status")) & 0b10
    await tb.wr("watchdog", "key", UNLOCK_KEY)
    await tb.wr("watchdog", "key", KICK_KEY)
    assert (await tb.rd("watchdog", "status")) == 0b1
    assert not int(dut.irq.value)
    await tb.wr("dac", "ch1", 9)
    await ClockCycles(dut.clk, 100)
    assert tb.board.codes == [ZERO, ZERO + 9, ZERO]


@cocotb.test()
async def intc_pending_enable_swirq(dut):
    tb = await TB(dut).start()
    assert await tb.rd("intc", "pending") == 0
    await tb.wr("intc", "swirq", 1 << 9)
    assert await tb.rd("intc", "pending") == 0 and not int(dut.irq.value)
    await tb.wr("intc", "enable", 1 << 9)
    assert await tb.rd("intc", "pending") == 1 << 9
    assert await tb.rd("intc", "active") == (1 << 31) | 9
    await FallingEdge(dut.clk)
    assert int(dut.irq.value)
    await tb.wr("intc", "swirq", 0)
    assert await tb.rd("intc", "active") == 0
    await FallingEdge(dut.clk)
    assert not int(dut.irq.value)
