"""Safety watchdog: exact trip, key protocol, DAC forced to 0 V; golden model."""

import random

import pytest

from hdl.watchdog import Watchdog, KICK_KEY, UNLOCK_KEY
from hdl.model.watchdog import WatchdogModel
from hdl.model.dac import BoardLatches
from hdl.dac import zero_code
from hdl.sopc import SoPC, memory_map
from hdl.sim import avalon_read, avalon_write

from hdlsim import run, checked_run
from test_timer import offsets, masks, model_vs_rtl, tick_equivalence


async def arm(ctx, dut, off):
    await avalon_write(ctx, dut.bus, off["key"], UNLOCK_KEY)
    await avalon_write(ctx, dut.bus, off["key"], KICK_KEY)


def test_disarmed_at_reset():
    dut = Watchdog(timeout=10)
    off = offsets(dut)

    async def tb(ctx):
        await ctx.tick().repeat(100)
        assert (await avalon_read(ctx, dut.bus, off["status"]))[0] == 0
        assert not ctx.get(dut.fault)
        # A kick while disarmed does not arm, nor fault.
        await avalon_write(ctx, dut.bus, off["key"], KICK_KEY)
        await ctx.tick().repeat(30)
        assert (await avalon_read(ctx, dut.bus, off["status"]))[0] == 0

    run(dut, tb)


@pytest.mark.parametrize("timeout", [1, 7, 50])
def test_trips_exactly_at_timeout(timeout):
    dut = Watchdog(timeout=timeout)
    off = offsets(dut)
    st = masks(dut, "status")

    async def tb(ctx):
        await avalon_write(ctx, dut.bus, off["control"], 1)     # ien
        await avalon_write(ctx, dut.bus, off["key"], UNLOCK_KEY)
        ctx.set(dut.bus.address, off["key"])
        ctx.set(dut.bus.writedata, KICK_KEY)
        ctx.set(dut.bus.write, 1)
        await ctx.tick()                       # the arming edge
        ctx.set(dut.bus.write, 0)
        for k in range(1, timeout):
            await ctx.tick()
            assert not ctx.get(dut.fault), f"tripped early, {k} cycles after arming"
        await ctx.tick()
        assert ctx.get(dut.fault) and ctx.get(dut.irq)
        status, _ = await avalon_read(ctx, dut.bus, off["status"])
        assert status == st["fault"] | st["timeout"]

    run(dut, tb)


def test_kicks_keep_it_armed():
    dut = Watchdog(timeout=20)
    off = offsets(dut)

    async def tb(ctx):
        await arm(ctx, dut, off)
        for _ in range(10):
            await ctx.tick().repeat(16)          # 16 idle + 2 bus cycles < 20
            await avalon_write(ctx, dut.bus, off["key"], KICK_KEY)
            assert not ctx.get(dut.fault)
        count, _ = await avalon_read(ctx, dut.bus, off["count"])
        assert count == 20 - 1
        assert (await avalon_read(ctx, dut.bus, off["status"]))[0] == 1

    run(dut, tb)


@pytest.mark.parametrize("key, be", [(0x12345678, 0xF), (UNLOCK_KEY, 0xF), (KICK_KEY, 0x7)])
def test_wrong_key_is_a_fault(key, be):
    dut = Watchdog(timeout=1000)
    off = offsets(dut)
    st = masks(dut, "status")

    async def tb(ctx):
        await arm(ctx, dut, off)
        await avalon_write(ctx, dut.bus, off["key"], key, byteenable=be)
        assert ctx.get(dut.fault)
        assert (await avalon_read(ctx, dut.bus, off["status"]))[0] == st["fault"] | st["badkey"]

    run(dut, tb)


def test_rearm_only_with_key_sequence():
    dut = Watchdog(timeout=30)
    off = offsets(dut)
    st = masks(dut, "status")

    async def tb(ctx):
        await arm(ctx, dut, off)
        await ctx.tick().repeat(40)
        assert ctx.get(dut.fault)
        for seq in ([KICK_KEY], [UNLOCK_KEY, 0, KICK_KEY], [UNLOCK_KEY, UNLOCK_KEY, 1]):
            for k in seq:
                await avalon_write(ctx, dut.bus, off["key"], k)
            # other registers do not re-arm either
            await avalon_write(ctx, dut.bus, off["status"], 0xFFFFFFFF)
            await avalon_write(ctx, dut.bus, off["control"], 0)
            assert ctx.get(dut.fault), f"re-armed by {seq}"
        await avalon_write(ctx, dut.bus, off["key"], UNLOCK_KEY)
        assert (await avalon_read(ctx, dut.bus, off["status"]))[0] & st["unlocked"]
        await avalon_write(ctx, dut.bus, off["timeout"], 500)     # used from this arm
        await avalon_write(ctx, dut.bus, off["key"], KICK_KEY)
        assert not ctx.get(dut.fault)
        assert (await avalon_read(ctx, dut.bus, off["status"]))[0] == st["armed"]
        count, _ = await avalon_read(ctx, dut.bus, off["count"])
        assert count == 500 - 3     # arming edge, its 2nd cycle, the status read

    run(dut, tb)


def test_zero_timeout_acts_as_one():
    dut = Watchdog(timeout=100)
    off = offsets(dut)

    async def tb(ctx):
        await avalon_write(ctx, dut.bus, off["timeout"], 0)
        await avalon_write(ctx, dut.bus, off["key"], UNLOCK_KEY)
        await avalon_write(ctx, dut.bus, off["key"], KICK_KEY)
        # count 1 after the arming edge → tripped at the next edge (2nd bus cycle)
        assert ctx.get(dut.fault)

    run(dut, tb)


def test_bad_parameters():
    with pytest.raises(ValueError, match="timeout must be an integer in 1..2\\*\\*32-1"):
        Watchdog(timeout=0)
    with pytest.raises(ValueError, match="timeout must be an integer"):
        WatchdogModel(timeout=2**32)


def test_sopc_fault_forces_dac_to_zero_volts():
    """A firmware stall: the DAC goes to 0 V by itself and stays there even while
    firmware keeps writing codes, until the watchdog is re-armed."""
    mm = memory_map()
    dut = SoPC()
    wd, dac = mm["watchdog"], mm["dac"]
    zero = zero_code(True)
    latched = {}

    async def board(ctx):
        """Two-rank latches on the pins (the golden board model): first rank
        transparent, second on LDAC."""
        latches = BoardLatches(channels=3)
        cycle = 0
        async for _, _, data, le, ldac in ctx.tick().sample(dut.dac.data, dut.dac.le,
                                                             dut.dac.ldac):
            cycle += 1
            latches.sample(cycle, data, le, ldac)
            latched["codes"] = latches.codes

    async def tb(ctx):
        bus = dut.bus
        await avalon_write(ctx, bus, wd.addr("timeout"), 400)
        await avalon_write(ctx, bus, wd.addr("key"), UNLOCK_KEY)
        await avalon_write(ctx, bus, wd.addr("key"), KICK_KEY)
        for c, v in enumerate((1000, -1000, 300)):
            await avalon_write(ctx, bus, dac.addr(f"ch{c}"), v & 0xFFFF)
        await ctx.tick().repeat(250)
        assert latched["codes"] == [zero + 1000, zero - 1000, zero + 300]
        # Firmware stalls in its kicks but keeps writing the DAC.
        for i in range(60):
            await avalon_write(ctx, bus, dac.addr("ch0"), 2047)
            await ctx.tick().repeat(8)
        status, _ = await avalon_read(ctx, bus, wd.addr("status"))
        assert status & wd["status"].field("fault").mask
        assert latched["codes"] == [zero] * 3
        for c in range(3):
            assert (await avalon_read(ctx, bus, dac.addr(f"out{c}")))[0] & 0xFFF == zero
        assert (await avalon_read(ctx, bus, dac.addr("status")))[0] & \
            dac["status"].field("forced").mask
        # Re-arm: the outputs stay at 0 V until firmware writes again.
        await avalon_write(ctx, bus, wd.addr("key"), UNLOCK_KEY)
        await avalon_write(ctx, bus, wd.addr("key"), KICK_KEY)
        await ctx.tick().repeat(100)
        assert latched["codes"] == [zero] * 3
        await avalon_write(ctx, bus, dac.addr("ch1"), 5)
        await ctx.tick().repeat(100)
        assert latched["codes"] == [zero, zero + 5, zero]

    checked_run(dut, dut.bus, tb, background=(board,))


def random_ops(rng, off, n):
    ops = []
    keys = [KICK_KEY] * 6 + [UNLOCK_KEY] * 3 + [0, 0x5A5A5A5B]
    for _ in range(n):
        r = rng.random()
        if r < 0.35:
            ops.append(("idle", rng.randrange(1, 40)))
        elif r < 0.55:
            ops.append(("read", rng.randrange(8)))
        elif r < 0.85:
            ops.append(("write", off["key"], rng.choice(keys),
                        rng.choice([0xF] * 8 + [0x3])))
        else:
            reg = rng.choice(["timeout", "control", "status", "count"])
            data = rng.randrange(0, 60) if reg == "timeout" else rng.randrange(1 << 32)
            ops.append(("write", off[reg], data, rng.choice([0xF, 0xF, 0x1])))
    return ops


@pytest.mark.parametrize("seed", [1, 2])
def test_model_matches_rtl(seed):
    dut = Watchdog(timeout=25)
    model = WatchdogModel(timeout=25)
    ops = random_ops(random.Random(seed), offsets(dut), 300)

    async def tb(ctx):
        await model_vs_rtl(ctx, dut, model, ops, pins=[(dut.fault, lambda: model.fault)])

    run(dut, tb)


@pytest.mark.parametrize("seed", range(5))
def test_model_tick_n_equals_n_ticks(seed):
    rng = random.Random(seed)
    off = {"status": 0, "control": 1, "timeout": 2, "count": 3, "key": 4}
    ops = random_ops(rng, off, 300)
    ops = [("idle", rng.randrange(1, 5000)) if o[0] == "idle" and rng.random() < 0.3 else o
           for o in ops]
    tick_equivalence(lambda: WatchdogModel(timeout=2000), ops, seed)


def test_model_next_event():
    model = WatchdogModel(timeout=1234)
    assert model.next_event(10**9) is None
    model.write(4, UNLOCK_KEY); model.tick(2)
    model.write(4, KICK_KEY); model.tick(1)
    n = model.next_event(10**9)
    assert n == 1234
    model.tick(n - 1)
    assert not model.fault
    model.tick(1)
    assert model.fault and model.next_event(10**9) is None
