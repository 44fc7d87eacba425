"""Link core: frames in and out through the buffers, overrun and errors, the
golden model cycle for cycle against the RTL."""

import random
from dataclasses import replace

import pytest

from hdl.link import Link
from hdl.model.link import LinkModel
from hdl.spec import link as spec
from hdl.sim import avalon_read, avalon_write

from hdlsim import run
from test_timer import offsets, masks, model_vs_rtl, tick_equivalence

STREAM_IN = ("rx_data", "rx_valid", "rx_last", "rx_err")
STREAM_OUT = ("tx_data", "tx_valid", "tx_last")


def frame_ops(data, *, err_at=None, gaps=()):
    """Ops that put ``data`` on the RX stream, one byte per cycle (an idle
    cycle before byte i for i in ``gaps``)."""
    ops = []
    for i, b in enumerate(data):
        if i in gaps:
            ops += [("set", "rx_valid", 0), ("idle", 1)]
        ops += [("set", "rx_valid", 1), ("set", "rx_data", b),
                ("set", "rx_last", int(i == len(data) - 1)),
                ("set", "rx_err", int(i == err_at)), ("idle", 1)]
    return ops + [("set", "rx_valid", 0), ("set", "rx_last", 0), ("set", "rx_err", 0)]


async def push(ctx, dut, data, *, err_at=None):
    for i, b in enumerate(data):
        ctx.set(dut.pins.rx_valid, 1)
        ctx.set(dut.pins.rx_data, b)
        ctx.set(dut.pins.rx_last, i == len(data) - 1)
        ctx.set(dut.pins.rx_err, i == err_at)
        await ctx.tick()
    ctx.set(dut.pins.rx_valid, 0)
    ctx.set(dut.pins.rx_last, 0)
    ctx.set(dut.pins.rx_err, 0)


async def read_frame(ctx, dut, off):
    n, _ = await avalon_read(ctx, dut.bus, off["rx_len"])
    out = bytearray()
    for _ in range((n + 3) // 4):
        w, _ = await avalon_read(ctx, dut.bus, off["rx_data"])
        out += w.to_bytes(4, "little")
    return bytes(out[:n]), bytes(out[n:])


async def send(ctx, dut, off, data):
    for k in range(0, len(data), 4):
        await avalon_write(ctx, dut.bus, off["tx_data"],
                           int.from_bytes(data[k:k + 4].ljust(4, b"\0"), "little"))
    await avalon_write(ctx, dut.bus, off["tx_len"], len(data))
    await avalon_write(ctx, dut.bus, off["tx_ctrl"], masks(dut, "tx_ctrl")["send"])


async def collect(ctx, dut, limit=4 * spec.FRAME_BYTES):
    """The bytes of the next TX frame, and the cycles from now to its first byte."""
    out = bytearray()
    for k in range(limit):
        if ctx.get(dut.pins.tx_valid):
            if not out:
                start = k
            out.append(ctx.get(dut.pins.tx_data))
            if ctx.get(dut.pins.tx_last):
                return bytes(out), start
        await ctx.tick()
    raise AssertionError(f"no complete TX frame within {limit} cycles ({len(out)} bytes)")


def test_description_registers_and_window():
    c = spec.describe()
    assert c.span == 64 and c.irq and [e.name for e in c.events] == [e.name for e in spec.EVENTS]
    assert c.register("geometry")["frame_bytes"].reset == spec.FRAME_BYTES
    assert (1 << spec.LEN_WIDTH) > spec.FRAME_BYTES


def test_the_link_core_moves_nothing_else():
    """With the link core the SoPC is the one without it plus a window in a free
    slot: every other peripheral, register, port and IRQ number is unchanged."""
    from hdl.spec.soc import SoPCConfig, system
    for config in (SoPCConfig(), SoPCConfig(clock_hz=12_000_000, qep_channels=1)):
        on, off = system(config), system(replace(config, link=False))
        assert [p for p in on.memory_map.peripherals if p.kind != "link"] == \
            list(off.memory_map.peripherals)
        for direction in ("in", "out"):
            ports = on.pins(direction)
            assert {k: v for k, v in ports.items() if not k.startswith("link__")} == \
                off.pins(direction)
            assert list(ports)[:len(off.pins(direction))] == list(off.pins(direction))


def test_protocol_frames_fit_the_buffer():
    """The protocol's longest frame is one link-core frame buffer."""
    from firmware.link import protocol
    assert protocol.MAX_FRAME == spec.FRAME_BYTES


@pytest.mark.parametrize("n", [1, 3, 4, 5, 1023, 1024])
def test_rx_frame_round_trip(n):
    dut = Link()
    off = offsets(dut)
    fl = masks(dut, "flags")
    st = masks(dut, "status")
    data = bytes(random.Random(n).randrange(256) for _ in range(n))

    async def tb(ctx):
        await avalon_write(ctx, dut.bus, off["irq_en"], fl["rx_frame"])
        assert not ctx.get(dut.irq)
        await push(ctx, dut, data)
        assert ctx.get(dut.irq)
        assert (await avalon_read(ctx, dut.bus, off["status"]))[0] == st["rx_full"]
        got, pad = await read_frame(ctx, dut, off)
        assert got == data and pad == bytes(len(pad))
        assert (await avalon_read(ctx, dut.bus, off["flags"]))[0] == fl["rx_frame"]
        await avalon_write(ctx, dut.bus, off["flags"], fl["rx_frame"])
        assert not ctx.get(dut.irq)
        await avalon_write(ctx, dut.bus, off["rx_ctrl"], 1)
        assert (await avalon_read(ctx, dut.bus, off["status"]))[0] == 0

    run(dut, tb)


def test_rx_overrun_error_and_too_long_frames_are_dropped():
    dut = Link()
    off = offsets(dut)
    fl = masks(dut, "flags")

    async def tb(ctx):
        await push(ctx, dut, b"first")
        await push(ctx, dut, b"second")                       # buffer full: dropped
        assert (await avalon_read(ctx, dut.bus, off["flags"]))[0] == \
            fl["rx_frame"] | fl["rx_overrun"]
        assert (await read_frame(ctx, dut, off))[0] == b"first"
        await avalon_write(ctx, dut.bus, off["rx_ctrl"], 1)
        await avalon_write(ctx, dut.bus, off["flags"], 0x1F)
        await push(ctx, dut, b"bad byte", err_at=3)
        await push(ctx, dut, bytes(spec.FRAME_BYTES + 1))
        assert (await avalon_read(ctx, dut.bus, off["flags"]))[0] == fl["rx_error"]
        assert (await avalon_read(ctx, dut.bus, off["status"]))[0] == 0
        await push(ctx, dut, b"third")
        assert (await read_frame(ctx, dut, off))[0] == b"third"

    run(dut, tb)


@pytest.mark.parametrize("n", [1, 2, 4, 7, 1024])
def test_tx_frame_on_the_stream(n):
    dut = Link()
    off = offsets(dut)
    fl = masks(dut, "flags")
    data = bytes(random.Random(n).randrange(256) for _ in range(n))

    async def tb(ctx):
        await avalon_write(ctx, dut.bus, off["irq_en"], fl["tx_done"])
        await send(ctx, dut, off, data)
        got, start = await collect(ctx, dut)
        assert got == data and start == 0      # byte 0 out as the send's transfer ends
        assert ctx.get(dut.irq)
        await ctx.tick()
        assert not ctx.get(dut.pins.tx_valid) and ctx.get(dut.pins.tx_data) == 0

    run(dut, tb)


def test_tx_errors_are_ignored_and_flagged():
    dut = Link()
    off = offsets(dut)
    fl = masks(dut, "flags")

    async def tb(ctx):
        for length in (0, spec.FRAME_BYTES + 1):
            await avalon_write(ctx, dut.bus, off["tx_len"], length)
            await avalon_write(ctx, dut.bus, off["tx_ctrl"], 1)
            assert (await avalon_read(ctx, dut.bus, off["status"]))[0] == 0
            assert (await avalon_read(ctx, dut.bus, off["flags"]))[0] == fl["tx_error"]
            await avalon_write(ctx, dut.bus, off["flags"], fl["tx_error"])
        await avalon_write(ctx, dut.bus, off["tx_len"], 100)
        await avalon_write(ctx, dut.bus, off["tx_ctrl"], 1)
        await avalon_write(ctx, dut.bus, off["tx_data"], 0x1234)    # while busy
        await avalon_write(ctx, dut.bus, off["tx_ctrl"], 1)         # while busy
        assert (await avalon_read(ctx, dut.bus, off["flags"]))[0] == fl["tx_error"]

    run(dut, tb)


# -- the golden model ----------------------------------------------------------

def random_ops(rng, off, n):
    ops = []
    regs = ["status", "rx_len", "rx_data", "rx_ctrl", "tx_len", "tx_data", "tx_ctrl",
            "geometry", "flags", "irq_en", "irq_force"]
    for _ in range(n):
        r = rng.random()
        if r < 0.15:
            size = rng.choice([1, 2, 3, 4, 5, 8, 9, 13]) if rng.random() < 0.97 else \
                rng.choice([spec.FRAME_BYTES, spec.FRAME_BYTES + 2])
            data = bytes(rng.randrange(256) for _ in range(size))
            err = rng.randrange(size) if rng.random() < 0.1 else None
            gaps = {rng.randrange(size) for _ in range(2)} if rng.random() < 0.2 else ()
            ops += frame_ops(data, err_at=err, gaps=gaps)
        elif r < 0.2:
            ops += [("set", rng.choice(STREAM_IN), rng.randrange(2)), ("idle", rng.randrange(4))]
        elif r < 0.3:
            ops.append(("idle", rng.randrange(1, 30)))
        elif r < 0.55:
            ops.append(("read", rng.choice([off["rx_data"]] * 4 + [off[k] for k in regs] +
                                           [11, 15])))
        else:
            reg = rng.choice(regs + ["tx_data", "tx_data", "tx_ctrl", "rx_ctrl", "tx_len"])
            data = {"tx_len": rng.choice([0, 1, 2, 3, 5, 9, 17, spec.FRAME_BYTES,
                                          spec.FRAME_BYTES + 1, 2047]),
                    "tx_ctrl": rng.randrange(4), "rx_ctrl": rng.randrange(4),
                    }.get(reg, rng.randrange(1 << 32))
            ops.append(("write", off[reg], data, rng.choice([0xF] * 6 + [0x1, 0x2, 0x0, 0x6])))
    return ops


@pytest.mark.parametrize("seed", range(4))
def test_model_matches_rtl(seed):
    dut = Link()
    model = LinkModel()
    ops = random_ops(random.Random(seed), offsets(dut), 250)

    async def tb(ctx):
        await model_vs_rtl(ctx, dut, model, ops,
                           pins=[(getattr(dut.pins, p), (lambda p=p: getattr(model, p)))
                                 for p in STREAM_OUT],
                           inputs={p: getattr(dut.pins, p) for p in STREAM_IN})

    run(dut, tb)


@pytest.mark.parametrize("seed", range(6))
def test_model_tick_n_equals_n_ticks(seed):
    rng = random.Random(seed)
    off = {r.name: r.offset for r in spec.describe().registers}
    ops = random_ops(rng, off, 300)
    ops = [("idle", rng.randrange(1, 3000)) if o[0] == "idle" and rng.random() < 0.3 else o
           for o in ops]
    tick_equivalence(LinkModel, ops, seed)


def test_model_next_event_is_exact():
    m = LinkModel()
    assert m.next_event(10**9) is None
    for k in range(3):
        m.write(5, 0x04030201 + k)
        m.tick(2)
    m.write(4, 10)
    m.tick(2)
    m.write(6, 1)
    assert m.next_event(10**9) == 2        # the send's edge, then byte 0 out
    m.tick(2)
    got = []
    while m.tx_valid:
        got.append(m.tx_data)
        m.tick(1)
    assert bytes(got) == bytes([1, 2, 3, 4, 2, 2, 3, 4, 3, 2])
    assert m.next_event(10**9) is None
