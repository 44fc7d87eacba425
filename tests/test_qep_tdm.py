"""hdl.qep_tdm in the Amaranth simulator, in lock-step with its golden model
(:class:`hdl.model.qep.QEPTDMModel`): every cycle the irq lines, every
transfer its waits and every read its data; and no memory is read and
written at one address in one cycle (``no_rw_check``).
"""

import pytest

from hdl.avalon import Response
from hdl.model.qep import CH_REGS, CH_STRIDE, QEPTDMModel, reg_offset
from hdl.qep_tdm import QEPTDM
from tests.hdlsim import run
from qep_regs import F, FWD, QMAP, ctrl, signed, random_pins, random_write


class Bus:
    """Drives the RTL and its golden model together, one clock edge at a time:
    every cycle the irq lines are compared, every transfer waits as long as
    the model says (``wait``) and every read returns what the model reads."""

    def __init__(self, ctx, dut, model):
        self.ctx, self.dut, self.model = ctx, dut, model
        self.n = dut.channels
        self.p = [[0, 0, 0] for _ in range(self.n)]
        self.waits = []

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
            assert self.ctx.get(self.dut.irq) == self.model.irq, f"irq, cycle {self.model.cycle}"

    async def _xfer(self, off, *, write, data=0, be=0xF):
        bus = self.dut.bus
        self.ctx.set(bus.address, off)
        self.ctx.set(bus.byteenable, be)
        self.ctx.set(bus.writedata, data & 0xFFFF_FFFF)
        self.ctx.set(bus.write if write else bus.read, 1)
        n = self.model.wait(off, write)
        assert n < 100, "waitrequest stuck"
        for _ in range(n):
            assert self.ctx.get(bus.waitrequest), f"word {off:#x}: RTL sampled before the model"
            await self.tick()
        assert self.ctx.get(bus.waitrequest)
        if write:
            self.model.write(off, data, be)
        else:
            expect = self.model.read(off)
        await self.tick()
        assert not self.ctx.get(bus.waitrequest), f"word {off:#x}: RTL waits longer than {n}"
        value = self.ctx.get(bus.readdata)
        resp = Response(self.ctx.get(bus.response))
        await self.tick()               # the completing edge, the request still up
        self.ctx.set(bus.write if write else bus.read, 0)
        if not write:
            assert value == expect, f"read word {off:#x}: RTL {value:#x}, model {expect:#x}"
        self.waits.append(n)
        return value, resp

    async def read(self, reg, ch=None):
        v, r = await self._xfer(reg_offset(reg, ch), write=False)
        assert r == Response.OKAY
        return v

    async def write(self, reg, data, ch=None, be=0xF):
        await self._xfer(reg_offset(reg, ch), write=True, data=data, be=be)

    async def quad(self, ch, steps, *, gap=8):
        st = FWD.index(tuple(self.p[ch][:2]))
        for _ in range(abs(steps)):
            st = (st + (1 if steps > 0 else -1)) % 4
            self.set_pins(ch, *FWD[st])
            await self.tick(gap)


def sim(test, *, channels=3, dut=None, background=(), clear=True):
    """Run ``test(bus)`` on ``dut`` (a new block of ``channels`` if None) in
    lock-step with :class:`hdl.model.qep.QEPTDMModel`, after the reset clear
    (``clear``), with the collision check and ``background``."""
    dut = dut if dut is not None else QEPTDM(channels=channels)
    channels = dut.channels
    out = {}

    async def tb(ctx):
        bus = Bus(ctx, dut, QEPTDMModel(channels=channels))
        if clear:
            await bus.tick(bus.model.clear_end)
        out["value"] = await test(bus)

    async def no_collision(ctx):
        # elaborated by the simulator before the first cycle
        async for _ in ctx.tick():
            for name, mem in dut.memories:
                for wp in mem.write_ports:
                    if not ctx.get(wp.en):
                        continue
                    for rp in mem.read_ports:
                        if ctx.get(rp.en) and ctx.get(rp.addr) == ctx.get(wp.addr):
                            raise AssertionError(f"memory {name}: read and write at "
                                                 f"{ctx.get(wp.addr)} in one cycle")
    run(dut, tb, background=[no_collision, *background])
    return out.get("value")


@pytest.mark.parametrize("channels", [1, 2, 3])
def test_counts_x4_each_channel(channels):
    async def t(bus):
        moves = [37, -21, 64][:channels]
        for k, n in enumerate(moves):
            await bus.quad(k, n)
        await bus.tick(16)
        return [signed("pos", await bus.read("pos", k)) for k in range(channels)]
    assert sim(t, channels=channels) == [37, -21, 64][:channels]


def test_load_max_wrap_and_snapshot():
    async def t(bus):
        await bus.write("max", 9, 1)
        await bus.write("ctrl", ctrl(max_en=1), 1)
        await bus.write("load", 7, 0)
        await bus.tick(8)
        await bus.quad(1, 12)          # 0..9 wraps: 12 up from 0 is 2
        await bus.quad(0, 3)
        await bus.tick(16)
        await bus.write("snapshot", 1)
        snap = [await bus.read("snap_pos", k) for k in range(3)]
        await bus.quad(0, 5)
        await bus.tick(16)
        after = [await bus.read("snap_pos", k) for k in range(3)]
        live = [await bus.read("pos", k) for k in range(3)]
        return snap, after, live, bus.waits
    snap, after, live, waits = sim(t)
    assert snap == [10, 2, 0] and after == snap and live == [15, 2, 0]
    assert 0 < max(waits) <= 6   # reads wait for their channel (and a snapshot)


def test_unit_timer_counts_edges_per_period():
    async def t(bus):
        await bus.write("ut_period", 600, 2)
        await bus.tick(700)
        await bus.quad(2, 80, gap=15)          # 1200 clocks, 40 edges a unit period
        return signed("ut_delta", await bus.read("ut_delta", 2))
    assert sim(t) in (39, 40, 41)


def test_index_latch_reset_and_flags():
    async def t(bus):
        await bus.write("ctrl", ctrl(idx_rst=1), 0)          # reset on every index
        await bus.write("irq_en", F["idx"], 0)
        await bus.tick(8)
        await bus.quad(0, 10)
        bus.set_pins(0, index=1)
        await bus.tick(8)
        irq = bus.ctx.get(bus.dut.irq)
        bus.set_pins(0, index=0)
        await bus.quad(0, 5)
        await bus.tick(8)
        return (await bus.read("idx_pos", 0), signed("pos", await bus.read("pos", 0)),
                await bus.read("flags", 0) & (F["idx"] | F["fidx"]),
                await bus.read("status", 0), irq, await bus.read("irq_pending"))
    idx_pos, pos, flags, status, irq, pending = sim(t)
    assert (idx_pos, pos, flags, irq, pending & 1) == (10, 5, F["idx"] | F["fidx"], 1, 1)
    assert status & (1 << 4)                       # idx_seen


def test_phase_error_count_and_clear():
    async def t(bus):
        await bus.quad(1, 2)
        bus.set_pins(1, a=1 - bus.p[1][0], b=1 - bus.p[1][1])   # A and B together
        await bus.tick(8)
        n = await bus.read("perr_count", 1)
        f = await bus.read("flags", 1) & F["perr"]
        await bus.write("cmd", 1 << 1, 1)                      # clr_perr
        await bus.tick(8)
        return n, f, await bus.read("perr_count", 1)
    assert sim(t) == (1, F["perr"], 0)


def test_watchdog_stall_and_capture_period():
    async def t(bus):
        await bus.write("wd_timeout", 90, 2)
        await bus.write("ctrl", ctrl(upps=2), 2)               # a unit position event per 4
        await bus.tick(8)
        await bus.quad(2, 12, gap=10)
        cap = await bus.read("cap_period", 2)
        await bus.tick(120)
        return cap, await bus.read("status", 2), await bus.read("flags", 2) & F["wd"]
    cap, status, wd = sim(t)
    # 4 edges 10 clocks apart: 40 clocks, the capture clock is one tick a step (P = 3)
    assert 12 <= (cap & 0xFFFF) <= 15
    assert status & (1 << 5) and wd == F["wd"]                 # stall, the wd flag


def test_info_and_holes():
    async def t(bus):
        info = await bus.read("info")
        assert [await bus.read(r, 1) for r in ("idx_pos", "ut_pos", "snap_pos")] == [0, 0, 0]
        v, r = await bus._xfer(reg_offset("snap_cap", 2) + 1, write=False)   # a hole after snap_cap
        return info, r
    info, resp = sim(t)
    assert info & 0xF == 3 and resp == Response.SLVERR


def test_in_the_sopc_the_register_map_is_the_other_blocks():
    """``SoPCConfig(qep_tdm=True)`` builds this block; its registers sit where the
    other block's do, with the same fields (only their descriptions differ)."""
    from hdl.qep import QEP
    from hdl.sopc import SoPC, SoPCConfig, silence
    parallel, tdm = SoPC(SoPCConfig()), SoPC(SoPCConfig(qep_tdm=True))
    silence(parallel), silence(tdm)
    assert type(tdm.peripherals["qep"]) is QEPTDM
    assert type(parallel.peripherals["qep"]) is QEP

    def layout(mm):
        return [(p.name, p.base, p.span, p.irq,
                 [(r.name, r.offset, [(f.name, f.shift, f.width, f.access) for f in r.fields])
                  for r in p.registers]) for p in mm.peripherals]
    assert layout(tdm.memory_map()) == layout(parallel.memory_map())
    assert {k: p.span for k, p in tdm.peripherals.items()} == \
        {k: p.span for k, p in parallel.peripherals.items()}
    assert tdm.memory_map()["qep"].params == {"channels": 3, "tdm": True}
    with pytest.raises(ValueError, match="not tdm=True: hdl.qep_tdm.QEPTDM is the other"):
        QEP(channels=3, tdm=True)
    with pytest.raises(ValueError, match="not tdm=False: hdl.qep.QEP is the other"):
        QEPTDM(channels=3, tdm=False)
    with pytest.raises(ValueError, match="qep_tdm must be a bool, not 1"):
        SoPCConfig(qep_tdm=1)


@pytest.mark.parametrize("seed", [1, 2])
def test_random_traffic_keeps_the_protocol_the_counts_and_the_configuration(seed):
    """Random bus traffic (configuration writes read back, position reads,
    snapshots, flag writes) while three encoders walk at random, under the
    Avalon-MM protocol checker: every transfer completes, every configuration
    register reads what was last written (its fields' bits), and the positions
    end at the net count of each walk. No memory collides (``sim``)."""
    import random
    from hdl.avalon import ProtocolChecker
    rng = random.Random(seed)
    dut = QEPTDM(channels=3)
    checker = ProtocolChecker(dut.bus, max_wait=16)
    regs = {r.name: r for r in QMAP.registers}
    masks = {r: sum(f.mask for f in regs[f"ch0_{r}"].fields)
             for r in ("ctrl", "max", "ut_period", "wd_timeout", "irq_en")}

    async def t(bus):
        ctx = bus.ctx
        net = [0, 0, 0]
        state = [0, 0, 0]
        next_edge = [rng.randrange(10, 30) for _ in range(3)]
        cycle = 0
        written = {}
        for _ in range(260):
            # the walks: an edge every 10..30 cycles per channel, random direction
            for _ in range(rng.randrange(1, 12)):
                cycle += 1
                for k in range(3):
                    if cycle >= next_edge[k]:
                        d = rng.choice((1, -1))
                        state[k] = (state[k] + d) % 4
                        net[k] += d
                        bus.set_pins(k, *FWD[state[k]])
                        next_edge[k] = cycle + rng.randrange(10, 30)
                await bus.tick()
            k = rng.randrange(3)
            op = rng.randrange(6)
            if op == 0:
                reg = rng.choice(("max", "ut_period", "wd_timeout", "irq_en"))
                value = rng.getrandbits(32)
                await bus.write(reg, value, k, be=rng.choice((0xF, 0x1, 0x6, 0xF)))
                written[(reg, k)] = None            # read back below, whatever lanes took
                got = await bus.read(reg, k)
                assert got & ~masks[reg] == 0, (reg, hex(got))
                written[(reg, k)] = got
            elif op == 1:
                filt = rng.choice((0, 1))
                value = ctrl(mode=0, filt=filt, ccps=rng.randrange(8), upps=rng.randrange(12))
                await bus.write("ctrl", value, k)
                assert await bus.read("ctrl", k) == value & masks["ctrl"]
            elif op == 2:
                await bus.read("pos", k)
            elif op == 3:
                await bus.write("snapshot", 1)
                await bus.read("snap_pos", k)
            elif op == 4:
                await bus.write("flags", 0x3FF, k)
            else:
                for (reg, kk), v in written.items():
                    assert await bus.read(reg, kk) == v, (reg, kk)
        await bus.tick(64)
        return ([signed("pos", await bus.read("pos", k)) for k in range(3)], net,
                max(bus.waits))

    pos, net, waits = sim(t, dut=dut, background=[checker.testbench])
    assert pos == net, (pos, net)
    assert waits <= 8 and len(checker.transfers) > 300


# -- random stimulus, RTL against the model -----------------------------------------

@pytest.mark.parametrize("channels,seed", [(3, 1), (3, 2), (2, 3), (1, 4)])
def test_random_equivalence(channels, seed):
    """Random pins (glitches, simultaneous edges) and random bus accesses of
    every word, long idle stretches the model jumps in one tick; every read,
    every wait and the irq line compared with the model."""
    import random
    rng = random.Random(seed)
    names = list(CH_REGS)
    n = channels

    async def skip(bus, k):
        await bus.ctx.tick().repeat(k)
        bus.model.tick(k)
        assert bus.ctx.get(bus.dut.irq) == bus.model.irq, f"irq after a skip of {k}"

    async def t(bus):
        reads = 0
        for _ in range(500):
            random_pins(rng, bus.set_pins, n)
            op = rng.random()
            k = rng.randrange(n)
            if op < 0.4:
                off = (reg_offset(rng.choice(names), k) if rng.random() < 0.85 else
                       rng.choice([0, 1, 2, 3, 0x1F, reg_offset("snap_cap", k) + 1,
                                   reg_offset("pos", 0) + n * CH_STRIDE]))
                await bus._xfer(off, write=False)
                reads += 1
            elif op < 0.6:
                name, v, be = random_write(rng)
                await bus.write(name, v, ch=k, be=be)
            elif op < 0.64:
                await bus.write("snapshot", 1)
            elif op < 0.66:
                await skip(bus, rng.randrange(50, 400))
            else:
                await bus.tick(rng.randrange(1, 6))
        assert reads > 150
    sim(t, channels=n)


def test_reads_before_the_clear_ends_wait_for_it():
    async def t(bus):
        await bus.tick(3)
        v, r = await bus._xfer(reg_offset("pos", 1), write=False)
        w1 = bus.waits[-1]
        await bus._xfer(reg_offset("load", 0), write=True, data=5)
        return w1, bus.model.cycle, await bus.read("pos", 0)
    w1, cycle, pos = sim(t, clear=False)
    assert w1 >= 14 - 3 and pos == 5


# -- the model on its own (and tests/test_qep.py test_model_*) -------------------

def test_model_load_outside_its_step_is_an_error():
    from hdl.model import qep as L
    m = QEPTDMModel(channels=3)
    m.tick(m.clear_end)
    off = L.reg_offset("load", 1)
    w = m.wait(off, True)
    if w == 0:
        m.tick(1)
    with pytest.raises(RuntimeError, match="load of channel 1 sampled in cycle"):
        m.write(off, 5)


def test_description_parameters():
    from hdl.spec.qep import describe, step_clocks
    assert [step_clocks(channels=n, tdm=True) for n in (1, 2, 3, 8)] == [2, 2, 3, 8]
    assert step_clocks(channels=3) == 1
    with pytest.raises(ValueError, match="QEP tdm must be a bool, not 1"):
        describe(channels=3, tdm=1)
    d = describe(channels=3, tdm=True)
    assert "clk / (P * 2^ccps)" in d.register("ch0_ctrl").field("ccps").desc
