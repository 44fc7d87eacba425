"""Interval timer (Intel Interval Timer semantics) and its golden model."""

import random

import pytest

from hdl.timer import IntervalTimer
from hdl.model.timer import IntervalTimerModel
from hdl.sim import avalon_read, avalon_write
from hdl.avalon import Response

from hdlsim import run, checked_run


def offsets(dut):
    """Word offsets of a bare peripheral's registers, from its description."""
    return {r.name: r.offset // 4 for r in dut.registers}


def masks(dut, reg):
    return {f.name: f.mask for f in next(r for r in dut.registers if r.name == reg).fields}


# -- model vs RTL harness (shared by the peripheral tests) --------------------------

async def model_vs_rtl(ctx, dut, model, ops, *, pins=(), inputs=()):
    """Run ``ops`` on the RTL ``dut`` (bare peripheral, word addresses) and on
    ``model`` together; compare every read, the irq and the named output pins
    (``pins``: ``(rtl_signal, model_getter)``) after every cycle of idle
    stretches and after every access. Ops: ``("idle", n)``, ``("read", off)``,
    ``("write", off, data, be)``, ``("set", name, value)`` for an input in
    ``inputs`` (``{name: rtl_signal}``; the model attribute has the same name)."""
    inputs = dict(inputs)
    has_irq = "irq" in dut.signature.members

    def check(where):
        if has_irq:
            assert bool(ctx.get(dut.irq)) == model.irq, f"irq differs {where}"
        for sig, get in pins:
            assert ctx.get(sig) == get(), f"pin {sig.name} differs {where}"

    for i, op in enumerate(ops):
        kind = op[0]
        if kind == "idle":
            for k in range(op[1]):
                await ctx.tick()
                model.tick(1)
                check(f"at op {i} {op}, idle cycle {k}")
        elif kind == "read":
            expect = model.read(op[1])
            data, resp = await avalon_read(ctx, dut.bus, op[1])
            model.tick(2)
            assert data == expect, (f"op {i} read offset {op[1]}: RTL {data:#x}, model "
                                    f"{expect:#x}")
        elif kind == "write":
            _, off, data, be = op
            model.write(off, data, be)
            await avalon_write(ctx, dut.bus, off, data, byteenable=be)
            model.tick(2)
        elif kind == "set":
            ctx.set(inputs[op[1]], op[2])
            setattr(model, op[1], op[2])
        else:
            raise ValueError(f"unknown op {op!r}")
        check(f"after op {i} {op}")


def tick_equivalence(make, ops, seed):
    """Apply ``ops`` to two models: one with ``tick(n)``, one with n × ``tick(1)``;
    their full state (``state()``: every state variable and the cycle) must
    agree after every op."""
    a, b = make(), make()
    rng = random.Random(seed)
    for op in ops:
        if op[0] == "idle":
            n = op[1]
            a.tick(n)
            for _ in range(n):
                b.tick(1)
        elif op[0] == "write":
            a.write(*op[1:]); b.write(*op[1:])
            a.tick(2); b.tick(1); b.tick(1)
        elif op[0] == "read":
            assert a.read(op[1]) == b.read(op[1])
            a.tick(2); b.tick(1); b.tick(1)
        elif op[0] == "set":
            setattr(a, op[1], op[2]); setattr(b, op[1], op[2])
        assert a.state() == b.state(), f"tick(n) and n x tick(1) differ after {op}"
        # next_event is exact: stepping that many cycles changes the irq / pins.
    return a


# -- directed tests -------------------------------------------------------------

def start_bits(dut, *fields):
    m = masks(dut, "control")
    return sum(m[f] for f in fields)


def test_period_exact_over_many_periods():
    dut = IntervalTimer(period=7)
    off = offsets(dut)
    period = 99
    rises = []

    async def tb(ctx):
        cycle = 0
        await avalon_write(ctx, dut.bus, off["periodl"], period)
        await avalon_write(ctx, dut.bus, off["periodh"], 0)
        await avalon_write(ctx, dut.bus, off["control"],
                           start_bits(dut, "ito", "cont", "start"))
        start_edge = 6 - 2 + 1     # the START write's first cycle ends at edge 5
        cycle = 6
        while len(rises) < 25:
            if ctx.get(dut.irq):
                rises.append(cycle)
                await avalon_write(ctx, dut.bus, off["status"], 0)   # ack
                cycle += 2
                assert not ctx.get(dut.irq)
            else:
                await ctx.tick()
                cycle += 1
        rises.insert(0, start_edge)

    run(dut, tb)
    gaps = {b - a for a, b in zip(rises, rises[1:])}
    assert gaps == {period + 1}, gaps


def test_default_period_is_one_millisecond():
    dut = IntervalTimer(period=49_999)
    off = offsets(dut)

    async def tb(ctx):
        assert (await avalon_read(ctx, dut.bus, off["periodl"]))[0] == 49_999 & 0xFFFF
        assert (await avalon_read(ctx, dut.bus, off["periodh"]))[0] == 0
        await avalon_write(ctx, dut.bus, off["control"], start_bits(dut, "ito", "start"))
        # START edge is the first of the two write cycles: 49 999 more edges to zero,
        # the TO edge is the 50 000th after START.
        await ctx.tick().repeat(50_000 - 2)
        assert not ctx.get(dut.irq)
        await ctx.tick()
        assert ctx.get(dut.irq)
        status, _ = await avalon_read(ctx, dut.bus, off["status"])
        assert status == masks(dut, "status")["to"]       # one-shot: stopped, RUN = 0

    run(dut, tb)


def test_snapshot_is_coherent():
    dut = IntervalTimer(period=0x0003_0000)
    off = offsets(dut)

    async def tb(ctx):
        await avalon_write(ctx, dut.bus, off["control"], start_bits(dut, "cont", "start"))
        # Counter = 0x30000 after the START edge; the snap write 10 cycles later
        # samples it at its first edge.
        await ctx.tick().repeat(9)
        await avalon_write(ctx, dut.bus, off["snapl"], 0xDEAD)
        expect = 0x30000 - 10 - 1 + 1   # START edge + 9 idle + 1 → 11 edges, 10 decrements
        lo, _ = await avalon_read(ctx, dut.bus, off["snapl"])
        await ctx.tick().repeat(100)
        hi, _ = await avalon_read(ctx, dut.bus, off["snaph"])
        assert hi << 16 | lo == expect
        # A second snapshot via snaph, across the 16-bit borrow.
        await avalon_write(ctx, dut.bus, off["snaph"], 0)
        lo2, _ = await avalon_read(ctx, dut.bus, off["snapl"])
        hi2, _ = await avalon_read(ctx, dut.bus, off["snaph"])
        assert hi2 << 16 | lo2 == expect - 104 - 2
        status, _ = await avalon_read(ctx, dut.bus, off["status"])
        assert status == masks(dut, "status")["run"]

    run(dut, tb)


def test_period_write_stops_and_reloads():
    dut = IntervalTimer(period=1000)
    off = offsets(dut)
    run_mask = masks(dut, "status")["run"]

    async def tb(ctx):
        await avalon_write(ctx, dut.bus, off["control"], start_bits(dut, "cont", "start"))
        await ctx.tick().repeat(50)
        assert (await avalon_read(ctx, dut.bus, off["status"]))[0] == run_mask
        await avalon_write(ctx, dut.bus, off["periodl"], 500)
        assert (await avalon_read(ctx, dut.bus, off["status"]))[0] == 0
        await avalon_write(ctx, dut.bus, off["snapl"], 0)
        assert (await avalon_read(ctx, dut.bus, off["snapl"]))[0] == 500
        # START counts on from the reloaded value.
        await avalon_write(ctx, dut.bus, off["control"], start_bits(dut, "cont", "start"))
        await avalon_write(ctx, dut.bus, off["snapl"], 0)
        # running from the START edge; one decrement before the snapshot edge
        assert (await avalon_read(ctx, dut.bus, off["snapl"]))[0] == 500 - 1
        await avalon_write(ctx, dut.bus, off["control"], start_bits(dut, "cont", "stop"))
        assert (await avalon_read(ctx, dut.bus, off["status"]))[0] == 0

    run(dut, tb)


def test_irq_ack_and_ito():
    dut = IntervalTimer(period=20)
    off = offsets(dut)
    to = masks(dut, "status")["to"]

    async def tb(ctx):
        await avalon_write(ctx, dut.bus, off["control"], start_bits(dut, "cont", "start"))
        await ctx.tick().repeat(30)
        status, _ = await avalon_read(ctx, dut.bus, off["status"])
        assert status & to and not ctx.get(dut.irq)        # TO without ITO: no irq
        await avalon_write(ctx, dut.bus, off["control"], start_bits(dut, "cont", "ito"))
        assert ctx.get(dut.irq)
        await avalon_write(ctx, dut.bus, off["status"], 0xFFFF)   # any value acks
        assert not ctx.get(dut.irq)
        assert (await avalon_read(ctx, dut.bus, off["status"]))[0] & to == 0

    checked_run(dut, dut.bus, tb)


def test_zero_period_times_out_once():
    """Documented: with period 0 the counter stays at zero; TO is set once only."""
    dut = IntervalTimer(period=5)
    off = offsets(dut)
    to = masks(dut, "status")["to"]
    run_m = masks(dut, "status")["run"]

    async def tb(ctx):
        await avalon_write(ctx, dut.bus, off["periodl"], 0)
        await avalon_write(ctx, dut.bus, off["control"],
                           start_bits(dut, "cont", "start", "ito"))
        await ctx.tick().repeat(3)
        assert (await avalon_read(ctx, dut.bus, off["status"]))[0] == to | run_m
        await avalon_write(ctx, dut.bus, off["status"], 0)
        await ctx.tick().repeat(40)
        assert (await avalon_read(ctx, dut.bus, off["status"]))[0] == run_m
        assert not ctx.get(dut.irq)

    run(dut, tb)


def test_one_shot_stops_and_reloads():
    dut = IntervalTimer(period=10)
    off = offsets(dut)

    async def tb(ctx):
        await avalon_write(ctx, dut.bus, off["control"], start_bits(dut, "start"))
        await ctx.tick().repeat(20)
        assert (await avalon_read(ctx, dut.bus, off["status"]))[0] == masks(dut, "status")["to"]
        await avalon_write(ctx, dut.bus, off["snaph"], 0)
        assert (await avalon_read(ctx, dut.bus, off["snapl"]))[0] == 10

    run(dut, tb)


def test_bad_parameters():
    with pytest.raises(ValueError, match="period must be an integer in 0..2\\*\\*32-1"):
        IntervalTimer(period=-1)
    with pytest.raises(ValueError, match="period must be an integer"):
        IntervalTimerModel(period=2**32)


# -- golden model ---------------------------------------------------------------

def random_ops(rng, off, n, *, period_max=60):
    ops = []
    for _ in range(n):
        r = rng.random()
        if r < 0.3:
            ops.append(("idle", rng.choice([1, 2, 3, 7, rng.randrange(1, 90)])))
        elif r < 0.6:
            ops.append(("read", rng.randrange(8)))
        else:
            reg = rng.choice(["status", "control", "control", "periodl", "periodh",
                              "snapl", "snaph"])
            data = {"control": rng.randrange(16), "periodl": rng.randrange(period_max),
                    "periodh": rng.choice([0, 0, 0, 1])}.get(reg, rng.randrange(1 << 32))
            ops.append(("write", off[reg], data, rng.choice([0xF, 0xF, 0xF, 0x1, 0x2, 0x0])))
    return ops


@pytest.mark.parametrize("seed", [1, 2])
def test_model_matches_rtl(seed):
    dut = IntervalTimer(period=40)
    model = IntervalTimerModel(period=40)
    rng = random.Random(seed)
    ops = random_ops(rng, offsets(dut), 250)

    async def tb(ctx):
        await model_vs_rtl(ctx, dut, model, ops)

    run(dut, tb)


@pytest.mark.parametrize("seed", range(6))
def test_model_tick_n_equals_n_ticks(seed):
    rng = random.Random(seed)
    dut_off = {"status": 0, "control": 1, "periodl": 2, "periodh": 3, "snapl": 4, "snaph": 5}
    ops = random_ops(rng, dut_off, 300, period_max=3000)
    ops = [("idle", rng.randrange(1, 20000)) if op[0] == "idle" and rng.random() < 0.3
           else op for op in ops]
    tick_equivalence(lambda: IntervalTimerModel(period=200), ops, seed)


def test_model_long_run_is_fast_and_next_event_exact():
    import time
    model = IntervalTimerModel(period=49_999)
    model.write(1, 0b0111)          # ITO | CONT | START
    model.tick(2)
    n = model.next_event(10**6)
    assert n == 50_000 - 1          # START edge + 49 999 edges → TO
    model.tick(n - 1)
    assert not model.irq
    model.tick(1)
    assert model.irq
    t0 = time.perf_counter()
    model.tick(50_000_000 * 40)     # 40 s at 50 MHz
    assert time.perf_counter() - t0 < 2.0
    assert model.irq and model.read(0) == 0b11
