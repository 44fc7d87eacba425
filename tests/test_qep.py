"""hdl.qep in the Amaranth simulator, in lock-step with its golden model.

Every scenario runs the RTL and :class:`hdl.model.qep.QEPModel` side by
side: every cycle the irq lines are compared and every bus read is checked
against the model's ``read`` before the test asserts the expected value.
Addresses come from the memory map.
"""

import copy
import random

import pytest

from hdl.avalon import Response
from hdl.model import qep as L
from hdl.model.qep import QEPModel, QEPTDMModel
from hdl.qep import QEP, QEPChannel
from hdl.sopc import SoPCConfig, memory_map
from tests.hdlsim import run
from qep_regs import F, FWD, woff, ctrl, signed, random_pins, random_write

MM = memory_map()
QMAP = MM["qep"]
CAP_FLAGS = F["cap"] | F["cap_dir"] | F["cap_ovf"]


class Lockstep:
    """Drives the RTL and the model together, one clock edge at a time."""

    def __init__(self, ctx, dut, model):
        self.ctx, self.dut, self.model = ctx, dut, model
        self.n = len(model.ch)
        self.p = [[0, 0, 0] for _ in range(self.n)]
        self.cycles = 0

    def set_pins(self, ch, a=None, b=None, index=None):
        for j, v in enumerate((a, b, index)):
            if v is not None:
                self.p[ch][j] = v & 1
        vec = [sum(self.p[k][j] << k for k in range(self.n)) for j in range(3)]
        self.model.a, self.model.b, self.model.index = vec
        self.ctx.set(self.dut.pins.a, vec[0])
        self.ctx.set(self.dut.pins.b, vec[1])
        self.ctx.set(self.dut.pins.index, vec[2])

    async def tick(self, n=1):
        for _ in range(n):
            await self.ctx.tick()
            self.model.tick(1)
            self.cycles += 1
            assert self.ctx.get(self.dut.irq) == self.model.irq, f"irq at cycle {self.cycles}"

    async def skip(self, n):
        """``n`` edges at full simulator speed (irq compared at the end)."""
        await self.ctx.tick().repeat(n)
        self.model.tick(n)
        self.cycles += n
        assert self.ctx.get(self.dut.irq) == self.model.irq

    async def read_off(self, off):
        bus = self.dut.bus
        self.ctx.set(bus.address, off)
        self.ctx.set(bus.byteenable, 0xF)
        self.ctx.set(bus.read, 1)
        expect = self.model.read(off)
        assert self.ctx.get(bus.waitrequest) == 1
        await self.tick()
        assert self.ctx.get(bus.waitrequest) == 0
        data = self.ctx.get(bus.readdata)
        resp = Response(self.ctx.get(bus.response))
        self.ctx.set(bus.read, 0)
        await self.tick()
        assert data == expect, f"read word {off:#x}: RTL {data:#x}, model {expect:#x}"
        return data, resp

    async def read(self, reg, ch=None):
        data, resp = await self.read_off(woff(reg, ch))
        assert resp == Response.OKAY
        return data

    async def flags(self, ch):
        """The channel's flags without the capture unit's (which runs always)."""
        return await self.read("flags", ch) & ~CAP_FLAGS

    async def sread(self, reg, ch=None):
        return signed(reg, await self.read(reg, ch))

    async def write_off(self, off, data, be=0xF):
        bus = self.dut.bus
        self.ctx.set(bus.address, off)
        self.ctx.set(bus.byteenable, be)
        self.ctx.set(bus.writedata, data & 0xFFFF_FFFF)
        self.ctx.set(bus.write, 1)
        self.model.write(off, data, be)
        await self.tick()
        self.ctx.set(bus.write, 0)
        await self.tick()

    async def write(self, reg, data, ch=None, be=0xF):
        await self.write_off(woff(reg, ch), data, be)

    async def quad(self, ch, steps, *, gap=3, phase=None):
        """Move channel ``ch`` by ``steps`` quadrature states (sign = direction),
        ``gap`` cycles per state."""
        st = FWD.index(tuple(self.p[ch][:2])) if phase is None else phase
        for _ in range(abs(steps)):
            st = (st + (1 if steps > 0 else -1)) % 4
            self.set_pins(ch, *FWD[st])
            await self.tick(gap)

    async def settle(self):
        await self.tick(8)


def sim(test, *, channels=3, vcd=None):
    dut = QEP(channels=channels)
    model = QEPModel(channels=channels)
    result = {}

    async def tb(ctx):
        ls = Lockstep(ctx, dut, model)
        await ls.tick(2)
        result["value"] = await test(ls)
    run(dut, tb, vcd=vcd)
    return result.get("value")


# -- layout ------------------------------------------------------------------

def test_layout_is_one_source():
    regs = {r.name: r for r in QMAP.registers}
    for name, off in L.GLOBAL_REGS.items():
        assert regs[name].offset == off * 4
    for k in range(SoPCConfig().qep_channels):
        for name, off in L.CH_REGS.items():
            assert regs[f"ch{k}_{name}"].offset == (L.CH_BASE + k * L.CH_STRIDE + off) * 4
    for reg, spec in (("ctrl", L.CTRL), ("status", L.STATUS), ("cmd", L.CMD),
                      ("cap_period", L.CAP_PERIOD), ("snap_cap", L.SNAP_CAP)):
        for fname, (shift, width) in spec.items():
            f = regs[f"ch2_{reg}"].field(fname)
            assert (f.shift, f.width) == (shift, width)
    for i, fname in enumerate(L.FLAGS):
        assert MM.field("qep", "ch1_flags", fname).shift == i
        assert MM.field("qep", "ch1_flags", fname).access == "RW1C"
    assert QMAP.base == 0x1000 and QMAP.irq == 2
    stride = QMAP.addr("ch1_pos") - QMAP.addr("ch0_pos")
    assert stride == QMAP.addr("ch2_flags") - QMAP.addr("ch1_flags") == L.CH_STRIDE * 4


def test_bad_parameters():
    with pytest.raises(ValueError, match=r"QEP channels must be an integer in 1..8, not 0"):
        QEP(channels=0)
    with pytest.raises(ValueError, match=r"QEP channels must be an integer in 1..8, not 9"):
        QEPModel(channels=9)
    with pytest.raises(ValueError, match=r"qep_channels must be an integer in 1..8, not 9"):
        SoPCConfig(qep_channels=9)
    with pytest.raises(ValueError, match=r"tick count"):
        QEPModel().tick(-1)
    assert len(memory_map(SoPCConfig(qep_channels=1))["qep"].registers) == 3 + len(L.CH_REGS)


def test_info_and_holes():
    async def t(ls):
        info = await ls.read("info")
        assert info & 0xF == 3
        assert (info >> 8) & 0xFF == QMAP.addr("ch1_ctrl") - QMAP.addr("ch0_ctrl")
        assert (info >> 16) & 0xFF == QMAP.addr("ch0_ctrl") - QMAP.base
        hole = woff("ch0_snap_cap") + 1
        data, resp = await ls.read_off(hole)
        assert (data, resp) == (0, Response.SLVERR)
        assert await ls.read("load", 0) == 0      # write-only reads 0
    sim(t)


# -- decode modes ----------------------------------------------------------

@pytest.mark.parametrize("mode,per_cycle", [(L.MODE_X4, 4), (L.MODE_X2, 2), (L.MODE_X1, 1)])
def test_quadrature_modes(mode, per_cycle):
    async def t(ls):
        await ls.write("ctrl", ctrl(mode=mode), ch=1)
        await ls.quad(1, 4 * 5)                     # 5 full cycles forward
        await ls.settle()
        assert await ls.sread("pos", 1) == 5 * per_cycle
        st = await ls.read("status", 1)
        assert st & (1 << L.STATUS["dir"][0])
        await ls.quad(1, -4 * 7)
        await ls.settle()
        assert await ls.sread("pos", 1) == -2 * per_cycle
        assert not (await ls.read("status", 1)) & (1 << L.STATUS["dir"][0])
        assert await ls.sread("pos", 0) == 0 and await ls.sread("pos", 2) == 0
        # invert the direction
        await ls.write("ctrl", ctrl(mode=mode, inv=1), ch=1)
        await ls.quad(1, 4 * 3)
        await ls.settle()
        assert await ls.sread("pos", 1) == -5 * per_cycle
        assert await ls.flags(1) & F["perr"] == 0
    sim(t)


def test_x1_no_hysteresis():
    """x1 counts at the same physical place both ways: jitter around the
    counting edge does not creep."""
    async def t(ls):
        await ls.write("ctrl", ctrl(mode=L.MODE_X1), ch=0)
        for _ in range(5):
            await ls.quad(0, 1)
            await ls.quad(0, -1)
        await ls.settle()
        assert await ls.sread("pos", 0) == 0
        await ls.quad(0, 1)
        await ls.settle()
        assert await ls.sread("pos", 0) == 1
    sim(t)


def test_direction_count_mode():
    async def t(ls):
        await ls.write("ctrl", ctrl(mode=L.MODE_DIR), ch=2)
        ls.set_pins(2, b=1)
        for _ in range(6):
            ls.set_pins(2, a=1)
            await ls.tick(2)
            ls.set_pins(2, a=0)
            await ls.tick(2)
        await ls.settle()
        assert await ls.sread("pos", 2) == 6
        ls.set_pins(2, b=0)
        for _ in range(10):            # A and B changing together is legal here
            ls.set_pins(2, a=1, b=0)
            await ls.tick(1)
            ls.set_pins(2, a=0)
            await ls.tick(1)
        await ls.settle()
        assert await ls.sread("pos", 2) == -4
        assert await ls.flags(2) & F["perr"] == 0
        await ls.write("ctrl", ctrl(mode=L.MODE_DIR, inv=1), ch=2)
        ls.set_pins(2, a=1)
        await ls.settle()
        assert await ls.sread("pos", 2) == -3
    sim(t)


# -- filter ------------------------------------------------------------------

@pytest.mark.parametrize("n", [0, 1, 3, 7])
def test_glitch_filter(n):
    """Pulses shorter than N samples are rejected, N samples and longer pass."""
    async def t(ls):
        await ls.write("ctrl", ctrl(mode=L.MODE_DIR, filt=n), ch=0)
        ls.set_pins(0, b=1)
        await ls.settle()
        expect = 0
        for width in range(1, 10):
            ls.set_pins(0, a=1)
            await ls.tick(width)
            ls.set_pins(0, a=0)
            await ls.tick(max(n, 1) + 4)
            expect += width >= n
            assert await ls.sread("pos", 0) == expect, f"pulse of {width} samples, N={n}"
        # index and B pass through the same filter
        ls.set_pins(0, index=1)
        await ls.tick(max(n - 1, 1) if n > 1 else 1)
        ls.set_pins(0, index=0)
        await ls.settle()
        assert bool(await ls.flags(0) & F["idx"]) == (n <= 1)
    sim(t)


def test_filter_latency():
    """A change reaches the position three edges after it is applied (N <= 1),
    N + 2 edges with the filter at N."""
    async def t(ls):
        for n, lat in ((0, 3), (1, 3), (4, 6)):
            await ls.write("ctrl", ctrl(filt=n), ch=0)
            await ls.write("load", 0, ch=0)
            ls.set_pins(0, a=1 - ls.p[0][0], b=0)
            for k in range(1, lat + 1):
                await ls.tick()
                # peek at the RTL core position combinationally after k edges
                v = ls.ctx.get(ls.dut.cores[0].pos)
                assert (v != 0) == (k >= lat), (n, k)
            await ls.settle()
    sim(t)


@pytest.mark.parametrize("old,new", [(4, 1), (4, 2), (1, 4), (3, 0), (2, 5)])
def test_filter_length_written_while_a_change_is_pending(old, new):
    """A write of ``ctrl.filt`` at every point of a pending change, RTL and model
    compared at every edge: the filters decide a cycle ahead with the length
    the write leaves (the RW port's ``next``). Deciding with the stored length
    instead (a shorter path, and what random writes never caught) fails here."""
    async def t(ls):
        for k in range(8):
            await ls.write("ctrl", ctrl(filt=old), ch=0)
            await ls.settle()
            await ls.write("load", 0, ch=0)
            ls.set_pins(0, a=1 - ls.p[0][0], b=ls.p[0][1])
            await ls.tick(k)
            await ls.write("ctrl", ctrl(filt=new), ch=0)
            for _ in range(10):
                rtl = ls.ctx.get(ls.dut.cores[0].pos)
                assert rtl == ls.model.ch[0].pos & 0xFFFF_FFFF, (k, ls.cycles)
                await ls.tick()
            assert abs(await ls.sread("pos", 0)) == 1       # counted, whichever way
            await ls.read("status", 0)
    sim(t)


# -- position counter ----------------------------------------------------------

def test_max_wrap_flags():
    async def t(ls):
        await ls.write("max", 9, ch=0)
        await ls.write("ctrl", ctrl(max_en=1), ch=0)
        await ls.quad(0, 12)
        await ls.settle()
        assert await ls.read("pos", 0) == 2
        fl = await ls.flags(0)
        assert fl & F["ovf"] and not fl & F["unf"]
        await ls.write("flags", F["ovf"], ch=0)
        assert await ls.flags(0) == 0
        await ls.quad(0, -5)
        await ls.settle()
        assert await ls.read("pos", 0) == 7
        assert await ls.flags(0) == F["unf"]
        # signed 32-bit wrap without max
        await ls.write("ctrl", 0, ch=0)
        await ls.write("flags", 0x3FF, ch=0)
        await ls.write("load", 0x7FFF_FFFE, ch=0)
        assert await ls.read("pos", 0) == 0x7FFF_FFFE
        await ls.quad(0, 1)
        await ls.settle()
        assert await ls.flags(0) == 0
        await ls.quad(0, 1)
        await ls.settle()
        assert await ls.read("pos", 0) == 0x8000_0000
        assert await ls.flags(0) == F["ovf"]
        await ls.quad(0, -1)
        await ls.settle()
        assert await ls.read("pos", 0) == 0x7FFF_FFFF
        assert await ls.flags(0) == F["ovf"] | F["unf"]
        # a partial-lane load writes the enabled bytes only (others 0)
        await ls.write("load", 0x1234_5678, ch=0, be=0b0011)
        assert await ls.read("pos", 0) == 0x5678
    sim(t)


# -- index -------------------------------------------------------------------

def test_index_latch_first_and_reset():
    async def t(ls):
        await ls.quad(1, 10)
        ls.set_pins(1, index=1)
        await ls.settle()
        assert await ls.read("idx_pos", 1) == 10
        fl = await ls.flags(1)
        assert fl & F["idx"] and fl & F["fidx"]
        assert await ls.read("status", 1) & (1 << L.STATUS["idx_seen"][0])
        await ls.write("flags", 0x3FF, ch=1)
        ls.set_pins(1, index=0)
        await ls.quad(1, 5)
        ls.set_pins(1, index=1)
        await ls.settle()
        assert await ls.read("idx_pos", 1) == 15
        assert await ls.flags(1) == F["idx"]          # not first any more
        assert await ls.read("pos", 1) == 15                  # no reset
        # reset on every index, falling edge
        await ls.write("ctrl", ctrl(idx_rst=1, idx_edge=1), ch=1)
        await ls.quad(1, 3)
        ls.set_pins(1, index=0)
        await ls.settle()
        assert await ls.read("idx_pos", 1) == 18
        assert await ls.read("pos", 1) == 0
        # reset on the first index only, after a rearm
        await ls.write("ctrl", ctrl(idx_rst=2), ch=1)
        await ls.write("cmd", 1 << L.CMD["rearm"][0], ch=1)
        assert not await ls.read("status", 1) & (1 << L.STATUS["idx_seen"][0])
        await ls.write("flags", 0x3FF, ch=1)
        for expect_pos in (0, 4):
            await ls.quad(1, 4)
            ls.set_pins(1, index=1)
            await ls.tick(4)
            ls.set_pins(1, index=0)
            await ls.settle()
            assert await ls.read("pos", 1) == expect_pos
        assert await ls.flags(1) == F["idx"] | F["fidx"]
    sim(t)


# -- phase error -----------------------------------------------------------

def test_phase_error():
    async def t(ls):
        await ls.quad(0, 6)
        await ls.settle()
        assert await ls.read("pos", 0) == 6
        a, b = ls.p[0][:2]
        ls.set_pins(0, a=1 - a, b=1 - b)                  # illegal: both at once
        await ls.settle()
        assert await ls.read("pos", 0) == 6               # not counted either way
        assert await ls.flags(0) == F["perr"]
        assert await ls.read("perr_count", 0) == 1
        await ls.quad(0, 3)                               # counting continues
        await ls.settle()
        assert await ls.read("pos", 0) == 9
        for _ in range(3):
            a, b = ls.p[0][:2]
            ls.set_pins(0, a=1 - a, b=1 - b)
            await ls.tick(3)
        assert await ls.read("perr_count", 0) == 4
        await ls.write("cmd", 1 << L.CMD["clr_perr"][0], ch=0)
        assert await ls.read("perr_count", 0) == 0
        assert await ls.flags(0) == F["perr"]
    sim(t)


def test_max_edge_rate():
    """One transition per clock counts without loss (N <= 1); two in one
    sample are a phase error; with N = 4 transitions 2 clocks apart pass."""
    async def t(ls):
        await ls.quad(0, 400, gap=1)
        await ls.settle()
        assert await ls.read("pos", 0) == 400
        assert await ls.flags(0) == 0
        await ls.write("ctrl", ctrl(filt=4), ch=2)
        await ls.quad(2, -300, gap=2)
        await ls.settle()
        assert await ls.sread("pos", 2) == -300
        assert await ls.flags(2) == 0
        # above the limit: two transitions inside one sample
        st = FWD.index(tuple(ls.p[0][:2]))
        for _ in range(50):
            st = (st + 2) % 4
            ls.set_pins(0, *FWD[st])
            await ls.tick(1)
        await ls.settle()
        assert await ls.read("pos", 0) == 400
        assert await ls.flags(0) == F["perr"]
        assert await ls.read("perr_count", 0) == 50
    sim(t)


# -- velocity --------------------------------------------------------------

def test_the_unit_timer_registers_are_ut_w_bits():
    # issue 16: ut_period, ut_delta and snap_delta are UT_W (24) bits, not 32:
    # a period up to 0.34 s at 50 MHz, a sum of up to 2^23 - 1 edges
    async def t(ls):
        await ls.write("ut_period", 0xFFFF_FFFF, ch=1)
        assert await ls.read("ut_period", 1) == (1 << L.UT_W) - 1   # RTL and model alike
        await ls.write("ut_period", 40, ch=1)
        await ls.quad(1, -30, gap=1)
        await ls.tick(40)
        d = await ls.read("ut_delta", 1)
        assert d >> L.UT_W == 0 and signed("ut_delta", d) < 0       # no bit above UT_W
    assert L.UT_W == 24
    sim(t)


def test_unit_timer():
    async def t(ls):
        await ls.write("ut_period", 100, ch=0)
        await ls.write("irq_en", F["ut"], ch=0)
        await ls.quad(0, 250, gap=4)                 # 1000 cycles, 25 edges per 100
        assert ls.ctx.get(ls.dut.irq)
        assert await ls.sread("ut_delta", 0) == 25
        up = await ls.sread("ut_pos", 0)
        assert 250 - 26 <= up <= 250
        await ls.write("flags", F["ut"], ch=0)
        await ls.quad(0, -100, gap=2)
        assert await ls.sread("ut_delta", 0) == -50
        # ut_pos steps by ut_delta from one time-out to the next
        await ls.write("ut_period", 2000, ch=0)
        await ls.write("ctrl", ctrl(mode=L.MODE_X2), ch=0)
        for _ in range(2):
            await ls.write("flags", F["ut"], ch=0)
            p0, d0 = ls.model.ch[0].ut_pos, ls.model.ch[0].ut_delta
            while not ls.model.irq:
                await ls.quad(0, 1, gap=7)
        assert await ls.sread("ut_pos", 0) - (p0 - (1 << 32) if p0 >> 31 else p0) == \
            await ls.sread("ut_delta", 0)
        await ls.write("ut_period", 0, ch=0)
        await ls.write("flags", F["ut"], ch=0)
        await ls.tick(300)
        assert await ls.flags(0) == 0
    sim(t)


def test_capture_unit():
    async def t(ls):
        # unit event every 4 edges, timer at clk/2; an edge every 6 cycles
        await ls.write("ctrl", ctrl(upps=2, ccps=1), ch=1)
        await ls.quad(1, 24, gap=6)
        cp = await ls.read("cap_period", 1)
        assert cp & 0xFFFF == 4 * 6 // 2 and not cp >> 16
        assert await ls.read("flags", 1) & F["cap"]
        await ls.write("flags", 0x3FF, ch=1)
        await ls.quad(1, 2, gap=6)
        await ls.quad(1, -2, gap=6)                # reverse inside a period
        cp = await ls.read("cap_period", 1)
        assert cp >> 17 & 1
        assert await ls.read("flags", 1) & F["cap_dir"]
        # overflow: timer at clk/128 saturates after 0xFFFF * 128 cycles; use
        # the model's arithmetic through a long idle
        await ls.write("ctrl", ctrl(upps=0, ccps=0), ch=1)
        await ls.write("flags", 0x3FF, ch=1)
        await ls.tick(40)
        assert await ls.read("snap_cap", 1) == 0
        await ls.write("snapshot", 1)
        sc = await ls.read("snap_cap", 1)
        assert sc >> 16 > 40
    sim(t)


@pytest.mark.parametrize("steps", [8, -8])
def test_first_motion_is_no_direction_change(steps):
    """From reset, the first unit position event reports no direction change,
    whichever way the shaft first turns (the direction resets to "down": a
    forward start looked like a reversal, with cap_period.dchg, the cap_dir
    flag and its interrupt); a real reversal after it still does."""
    async def t(ls):
        await ls.write("ctrl", ctrl(upps=1, ccps=0), ch=0)      # an event every 2 edges
        await ls.write("irq_en", F["cap_dir"], ch=0)
        await ls.quad(0, steps, gap=6)
        assert await ls.read("flags", 0) & F["cap"]
        assert not await ls.read("cap_period", 0) >> 17 & 1
        assert not await ls.read("flags", 0) & F["cap_dir"]
        assert not ls.ctx.get(ls.dut.irq)
        await ls.quad(0, -steps // abs(steps) * 2, gap=6)       # now reverse
        assert await ls.read("cap_period", 0) >> 17 & 1
        assert await ls.read("flags", 0) & F["cap_dir"]
        assert ls.ctx.get(ls.dut.irq)
    sim(t, channels=1)


def test_capture_overflow_model_and_rtl():
    async def t(ls):
        await ls.write("ctrl", ctrl(upps=0, ccps=0), ch=0)
        await ls.write("irq_en", F["cap_ovf"], ch=0)
        await ls.quad(0, 1)
        n = ls.model.next_event(1 << 20)
        assert n is not None and 0xFFFF - 20 < n <= 0xFFFF
        await ls.skip(n - 1)
        assert not ls.ctx.get(ls.dut.irq)
        await ls.tick(1)
        assert ls.ctx.get(ls.dut.irq)
        await ls.quad(0, 1)
        cp = await ls.read("cap_period", 0)
        assert cp == 0xFFFF | 1 << 16
    sim(t, channels=1)


def test_watchdog():
    async def t(ls):
        await ls.write("wd_timeout", 50, ch=2)
        await ls.write("irq_en", F["wd"], ch=2)
        for _ in range(10):
            await ls.quad(2, 1, gap=20)
        assert not ls.model.irq and await ls.flags(2) == 0
        await ls.tick(60)
        assert ls.ctx.get(ls.dut.irq)
        assert await ls.flags(2) == F["wd"]
        assert await ls.read("status", 2) & (1 << L.STATUS["stall"][0])
        await ls.write("flags", F["wd"], ch=2)
        await ls.tick(100)
        assert await ls.flags(2) == 0          # fires once per stall
        await ls.quad(2, 1)
        assert not await ls.read("status", 2) & (1 << L.STATUS["stall"][0])
    sim(t)


# -- interrupts and snapshot ------------------------------------------------

def test_irq_force_enable_rw1c():
    async def t(ls):
        for k in range(3):
            for i, name in enumerate(L.FLAGS):
                await ls.write("irq_force", F[name], ch=k)
                assert await ls.read("flags", k) == F[name]
                assert not ls.ctx.get(ls.dut.irq)
                await ls.write("irq_en", F[name], ch=k)
                assert ls.ctx.get(ls.dut.irq)
                assert await ls.read("irq_pending") == 1 << k
                await ls.write("flags", F[name], ch=k)
                assert not ls.ctx.get(ls.dut.irq)
                assert await ls.read("irq_pending") == 0
                await ls.write("irq_en", 0, ch=k)
        # set wins over a clear at the same edge
        await ls.write("irq_en", F["perr"], ch=0)
        await ls.quad(0, 2)
        a, b = ls.p[0][:2]
        ls.set_pins(0, a=1 - a, b=1 - b)
        await ls.tick(2)              # the error lands at the write's edge
        await ls.write("flags", F["perr"], ch=0)
        assert await ls.flags(0) == F["perr"]
    sim(t)


def test_snapshot_same_cycle():
    async def t(ls):
        for k in range(3):
            await ls.write("ut_period", 37 + k, ch=k)
        # all three channels move at different speeds while the snapshot lands
        phases = [0, 0, 0]
        for step in range(60):
            for k in range(3):
                if step % (k + 1) == 0:
                    phases[k] = (phases[k] + (1 if k != 1 else -1)) % 4
                    ls.set_pins(k, *FWD[phases[k]])
            if step == 40:
                off = woff("snapshot")
                expect = [(ls.model.read(woff("pos", k)), ls.model.read(woff("ut_delta", k)))
                          for k in range(3)]
                ls.ctx.set(ls.dut.bus.address, off)
                ls.ctx.set(ls.dut.bus.writedata, 1)
                ls.ctx.set(ls.dut.bus.byteenable, 0xF)
                ls.ctx.set(ls.dut.bus.write, 1)
                ls.model.write(off, 1)
                await ls.tick()
                ls.ctx.set(ls.dut.bus.write, 0)
            await ls.tick()
        for k in range(3):
            assert await ls.read("snap_pos", k) == expect[k][0]
            assert await ls.read("snap_delta", k) == expect[k][1]
        assert expect[0][0] != expect[2][0]
    sim(t)


# -- model vs RTL, random --------------------------------------------------

@pytest.mark.parametrize("seed", [1, 2])
def test_random_equivalence(seed):
    """Random pins (glitches, simultaneous edges) and random bus accesses;
    every read and the irq line compared with the model."""
    rng = random.Random(seed)
    names = list(L.CH_REGS)

    async def t(ls):
        reads = 0
        for _ in range(700):
            random_pins(rng, ls.set_pins, 3)
            op = rng.random()
            k = rng.randrange(3)
            if op < 0.45:
                await ls.read_off(woff(rng.choice(names), k) if rng.random() < 0.9 else
                                  rng.choice([0, 1, 2, 3, 0x1F, woff("snap_cap", k) + 1]))
                reads += 1
            elif op < 0.6:
                name, v, be = random_write(rng)
                await ls.write(name, v, ch=k, be=be)
            elif op < 0.63:
                await ls.write("snapshot", 1)
            else:
                await ls.tick(rng.randrange(1, 6))
        assert reads > 200
    sim(t)


# -- the model on its own (both QEP models: this block's and hdl.qep_tdm's) -----------

MODELS = [QEPModel, QEPTDMModel]


def _random_model(cls, rng, channels=3):
    m = cls(channels=channels)
    m.tick(getattr(m, "clear_end", 0))
    for k in range(channels):
        for name, v in (("ctrl", ctrl(ccps=rng.randrange(8), upps=rng.randrange(12),
                                      filt=rng.randrange(6), mode=rng.randrange(4))),
                        ("ut_period", rng.choice([0, rng.randrange(1, 500)])),
                        ("wd_timeout", rng.choice([0, rng.randrange(1, 3000)])),
                        ("irq_en", rng.getrandbits(10))):
            m.write(L.reg_offset(name, k), v)
            m.tick(2)
    return m


@pytest.mark.parametrize("cls", MODELS)
def test_model_tick_n_equals_n_ticks(cls):
    rng = random.Random(7)
    for trial in range(24):
        n_ch = rng.choice([1, 2, 3, 5])
        m1 = _random_model(cls, rng, n_ch)
        m2 = copy.deepcopy(m1)
        for _ in range(8):
            m1.a = m2.a = rng.getrandbits(n_ch)
            m1.b = m2.b = rng.getrandbits(n_ch)
            m1.index = m2.index = rng.getrandbits(n_ch)
            n = rng.choice([1, 2, 5, 17, 300, 3000] + ([70000] if trial < 2 else []))
            m1.tick(n)
            for _ in range(n):
                m2.tick(1)
            assert [m1.channel_state(k) for k in range(n_ch)] == \
                [m2.channel_state(k) for k in range(n_ch)], (trial, n)
            assert m1.irq == m2.irq
            for off in range(L.reg_offset("ctrl", 0), L.reg_offset("snap_cap", n_ch - 1) + 1):
                assert m1.read(off) == m2.read(off)


@pytest.mark.parametrize("cls", MODELS)
def test_model_next_event(cls):
    rng = random.Random(11)
    found = 0
    for trial in range(60):
        m = _random_model(cls, rng)
        for k in range(3):
            m.write(L.reg_offset("flags", k), 0x3FF)
            m.tick(2)
        m.a, m.b, m.index = rng.getrandbits(3), rng.getrandbits(3), rng.getrandbits(3)
        n = m.next_event(1 << 22)
        if n is None:
            ref = copy.deepcopy(m)
            irq0 = ref.irq
            ref.tick(1 << 22)
            assert ref.irq == irq0 or m.irq
            continue
        found += 1
        irq0 = m.irq
        if n > 1:
            m.tick(n - 1)
            assert m.irq == irq0, trial
        m.tick(1)
        assert m.irq != irq0, trial
    assert found > 20


def test_model_perr_counter_saturates():
    m = QEPModel(channels=1)
    for i in range(L.PERR_MAX + 5):
        m.a = m.b = (i + 1) & 1
        m.tick(3)
    assert m.read(L.reg_offset("perr_count", 0)) == L.PERR_MAX
    assert m.read(L.reg_offset("pos", 0)) == 0


def test_core_has_plain_ports():
    core = QEPChannel()
    assert set(core.signature.members) >= {"a", "b", "index", "pos", "events", "ctrl"}
    from hdl.sopc import silence
    silence(core)


def test_in_the_sopc():
    """Through the SoPC host port: byte addresses from the memory map, pins
    ``qep__a/b/index``, the block's irq on interrupt line 2."""
    from hdl.sim import avalon_read, avalon_write
    from hdl.sopc import SoPC
    dut = SoPC()
    qep = dut.peripherals["qep"]
    intc = dut.peripherals.get("intc")

    async def tb(ctx):
        await ctx.tick().repeat(2)
        data, resp = await avalon_read(ctx, dut.bus, MM.addr("qep", "info"))
        assert resp == Response.OKAY and data & 0xF == 3
        for st in [1, 2, 3, 0, 1, 2]:
            a, b = FWD[st]
            ctx.set(dut.qep.a, a << 1)
            ctx.set(dut.qep.b, b << 1)
            await ctx.tick().repeat(2)
        await ctx.tick().repeat(4)
        data, _ = await avalon_read(ctx, dut.bus, MM.addr("qep", "ch1_pos"))
        assert data == 6
        await avalon_write(ctx, dut.bus, MM.addr("qep", "ch2_irq_en"), F["wd"])
        await avalon_write(ctx, dut.bus, MM.addr("qep", "ch2_irq_force"), F["wd"])
        assert ctx.get(qep.irq)
        if intc is not None:
            assert ctx.get(intc.irq_in) >> QMAP.irq & 1
    run(dut, tb)
