"""hdl.qep_tdm (branch ``tdm``) in the Amaranth simulator: function, and that no
memory is read and written at one address in one cycle (``no_rw_check``).

No golden model follows this core yet: these tests check counts and
registers against what the stimulus implies, not cycle for cycle.
"""

import pytest

from hdl.avalon import Response
from hdl.qep_tdm import QEPTDM
from tests.hdlsim import run
from qep_regs import F, FWD, QMAP, woff, ctrl, signed


class Bus:
    def __init__(self, ctx, dut, n):
        self.ctx, self.dut, self.n = ctx, dut, n
        self.p = [[0, 0, 0] for _ in range(n)]
        self.waits = []

    def set_pins(self, ch, a=None, b=None, index=None):
        for j, v in enumerate((a, b, index)):
            if v is not None:
                self.p[ch][j] = v & 1
        vec = [sum(self.p[k][j] << k for k in range(self.n)) for j in range(3)]
        self.ctx.set(self.dut.pins.a, vec[0])
        self.ctx.set(self.dut.pins.b, vec[1])
        self.ctx.set(self.dut.pins.index, vec[2])

    async def _xfer(self, off, *, write, data=0, be=0xF):
        bus = self.dut.bus
        self.ctx.set(bus.address, off)
        self.ctx.set(bus.byteenable, be)
        self.ctx.set(bus.writedata, data & 0xFFFF_FFFF)
        self.ctx.set(bus.write if write else bus.read, 1)
        n = 0
        while self.ctx.get(bus.waitrequest):
            await self.ctx.tick()
            n += 1
            assert n < 100, "waitrequest stuck"
        value = self.ctx.get(bus.readdata)
        resp = Response(self.ctx.get(bus.response))
        await self.ctx.tick()
        self.ctx.set(bus.write if write else bus.read, 0)
        self.waits.append(n)
        return value, resp

    async def read(self, reg, ch=None):
        v, r = await self._xfer(woff(reg, ch), write=False)
        assert r == Response.OKAY
        return v

    async def write(self, reg, data, ch=None, be=0xF):
        await self._xfer(woff(reg, ch), write=True, data=data, be=be)

    async def quad(self, ch, steps, *, gap=8):
        st = FWD.index(tuple(self.p[ch][:2]))
        for _ in range(abs(steps)):
            st = (st + (1 if steps > 0 else -1)) % 4
            self.set_pins(ch, *FWD[st])
            await self.ctx.tick().repeat(gap)


def sim(test, *, channels=3, dut=None, background=()):
    """Run ``test(bus)`` after the reset clear, on ``dut`` (a new block of
    ``channels`` if None), with the collision check and ``background``."""
    dut = dut if dut is not None else QEPTDM(channels=channels)
    channels = dut.channels
    out = {}

    async def tb(ctx):
        bus = Bus(ctx, dut, channels)
        await ctx.tick().repeat(4 * channels + 2)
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
        await bus.ctx.tick().repeat(16)
        return [signed("pos", await bus.read("pos", k)) for k in range(channels)]
    assert sim(t, channels=channels) == [37, -21, 64][:channels]


def test_load_max_wrap_and_snapshot():
    async def t(bus):
        await bus.write("max", 9, 1)
        await bus.write("ctrl", ctrl(max_en=1), 1)
        await bus.write("load", 7, 0)
        await bus.ctx.tick().repeat(8)
        await bus.quad(1, 12)          # 0..9 wraps: 12 up from 0 is 2
        await bus.quad(0, 3)
        await bus.ctx.tick().repeat(16)
        await bus.write("snapshot", 1)
        snap = [await bus.read("snap_pos", k) for k in range(3)]
        await bus.quad(0, 5)
        await bus.ctx.tick().repeat(16)
        after = [await bus.read("snap_pos", k) for k in range(3)]
        live = [await bus.read("pos", k) for k in range(3)]
        return snap, after, live, bus.waits
    snap, after, live, waits = sim(t)
    assert snap == [10, 2, 0] and after == snap and live == [15, 2, 0]
    assert max(waits) <= 6 and 3 in waits   # reads wait for their channel (and a snapshot)


def test_unit_timer_counts_edges_per_period():
    async def t(bus):
        await bus.write("ut_period", 600, 2)
        await bus.ctx.tick().repeat(700)
        await bus.quad(2, 80, gap=15)          # 1200 clocks, 40 edges a unit period
        return signed("ut_delta", await bus.read("ut_delta", 2))
    assert sim(t) in (39, 40, 41)


def test_index_latch_reset_and_flags():
    async def t(bus):
        await bus.write("ctrl", ctrl(idx_rst=1), 0)          # reset on every index
        await bus.write("irq_en", F["idx"], 0)
        await bus.ctx.tick().repeat(8)
        await bus.quad(0, 10)
        bus.set_pins(0, index=1)
        await bus.ctx.tick().repeat(8)
        irq = bus.ctx.get(bus.dut.irq)
        bus.set_pins(0, index=0)
        await bus.quad(0, 5)
        await bus.ctx.tick().repeat(8)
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
        await bus.ctx.tick().repeat(8)
        n = await bus.read("perr_count", 1)
        f = await bus.read("flags", 1) & F["perr"]
        await bus.write("cmd", 1 << 1, 1)                      # clr_perr
        await bus.ctx.tick().repeat(8)
        return n, f, await bus.read("perr_count", 1)
    assert sim(t) == (1, F["perr"], 0)


def test_watchdog_stall_and_capture_period():
    async def t(bus):
        await bus.write("wd_timeout", 90, 2)
        await bus.write("ctrl", ctrl(upps=2), 2)               # a unit position event per 4
        await bus.ctx.tick().repeat(8)
        await bus.quad(2, 12, gap=10)
        cap = await bus.read("cap_period", 2)
        await bus.ctx.tick().repeat(120)
        return cap, await bus.read("status", 2), await bus.read("flags", 2) & F["wd"]
    cap, status, wd = sim(t)
    # 4 edges 10 clocks apart: 40 clocks, the capture clock is one tick a step (P = 3)
    assert 12 <= (cap & 0xFFFF) <= 15
    assert status & (1 << 5) and wd == F["wd"]                 # stall, the wd flag


def test_info_and_holes():
    async def t(bus):
        info = await bus.read("info")
        assert [await bus.read(r, 1) for r in ("idx_pos", "ut_pos", "snap_pos")] == [0, 0, 0]
        v, r = await bus._xfer(woff("snap_cap", 2) + 1, write=False)   # a hole after snap_cap
        return info, r
    info, resp = sim(t)
    assert info & 0xF == 3 and resp == Response.SLVERR


def test_in_the_sopc_the_memory_map_is_unchanged():
    from hdl.sopc import SoPC, SoPCConfig, silence
    shipped, tdm = SoPC(SoPCConfig()), SoPC(SoPCConfig(), rtl={"qep": QEPTDM})
    silence(shipped), silence(tdm)
    assert type(tdm.peripherals["qep"]) is QEPTDM
    assert tdm.memory_map() == shipped.memory_map()
    assert {k: p.span for k, p in tdm.peripherals.items()} == \
        {k: p.span for k, p in shipped.peripherals.items()}
    with pytest.raises(ValueError, match=r"rtl: no slot of core kind \['qepx'\]"):
        SoPC(SoPCConfig(), rtl={"qepx": QEPTDM})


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
                await ctx.tick()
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
        await ctx.tick().repeat(64)
        return ([signed("pos", await bus.read("pos", k)) for k in range(3)], net,
                max(bus.waits))

    pos, net, waits = sim(t, dut=dut, background=[checker.testbench])
    assert pos == net, (pos, net)
    assert waits <= 8 and len(checker.transfers) > 300
