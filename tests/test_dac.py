"""AD7541 DAC interface: strobe timing cycle by cycle, simultaneous update,
code conversion, force_safe; golden model against the RTL."""

import random

import pytest

from hdl.dac import DAC, min_cycles, to_code, zero_code, LATCH_NS, MARGIN_NS
from hdl.model.dac import DACModel, BoardLatches
from hdl.sim import avalon_read, avalon_write

from hdlsim import run
from test_timer import offsets, masks, model_vs_rtl, tick_equivalence

T_NS = 20.0   # 50 MHz


def timing_word(setup, pulse, hold, settle):
    return setup | pulse << 4 | hold << 8 | settle << 16


def expected_waveform(t, channels, codes, n_ch=3):
    """Pins (data, le, ldac) per cycle of one update sequence after the start
    edge, from the programmed timing ``t`` (dict)."""
    wave = []
    data = None
    for c in channels:
        data = codes[c]
        wave += [(data, 0, 0)] * t["setup"]
        wave += [(data, 1 << c, 0)] * t["pulse"]
        wave += [(data, 0, 0)] * t["hold"]
    wave += [(data, 0, 0)] * t["setup"]
    wave += [(data, 0, 1)] * t["pulse"]
    wave += [(data, 0, 0)] * t["settle"]
    return wave


def test_min_cycles_at_50mhz_meet_the_datasheet():
    m = min_cycles(50_000_000)
    assert m == {"setup": 1, "pulse": 2, "hold": 1, "settle": 51}
    L = LATCH_NS
    assert m["pulse"] * T_NS >= max(L["tw_le"], L["tw_cp"]) + MARGIN_NS
    assert m["hold"] * T_NS >= L["th_le"] + MARGIN_NS
    assert (m["setup"] + m["pulse"]) * T_NS >= L["tsu_le"] + MARGIN_NS
    assert (m["pulse"] + m["hold"] + m["setup"]) * T_NS >= \
        L["tpd_le_q"] + L["tsu_cp"] + MARGIN_NS
    assert (m["pulse"] + m["settle"]) * T_NS >= L["tpd_cp_q"] + L["ts_dac"] + MARGIN_NS
    # one cycle less would violate something
    assert (m["pulse"] - 1) * T_NS < L["tw_le"] + MARGIN_NS
    assert (m["pulse"] - 1 + m["settle"]) * T_NS < L["tpd_cp_q"] + L["ts_dac"] + MARGIN_NS
    assert min_cycles(100_000_000)["pulse"] == 3


def test_code_conversion():
    assert to_code(0) == (2048, False)
    assert to_code(-2048) == (0, False)
    assert to_code(2047) == (4095, False)
    assert to_code(3000) == (4095, True)
    assert to_code(-3000) == (0, True)
    assert to_code(-5, bipolar=False) == (0, True)
    assert to_code(5000, bipolar=False) == (4095, True)
    assert zero_code(True) == 0x800 and zero_code(False) == 0


async def capture(ctx, dut, n):
    out = []
    for _ in range(n):
        await ctx.tick()
        out.append((ctx.get(dut.pins.data), ctx.get(dut.pins.le), ctx.get(dut.pins.ldac)))
    return out


@pytest.mark.parametrize("timing", [None, (3, 5, 2, 10), (0, 1, 0, 0)])
def test_strobe_timing_cycle_by_cycle(timing):
    dut = DAC()
    off = offsets(dut)
    mins = dut.mins
    if timing is None:
        t = dict(mins)
    else:
        keys = ("setup", "pulse", "hold", "settle")
        t = {k: max(v, mins[k]) for k, v in zip(keys, timing)}    # clamped

    async def tb(ctx):
        if timing is not None:
            await avalon_write(ctx, dut.bus, off["timing"], timing_word(*timing))
            got, _ = await avalon_read(ctx, dut.bus, off["timing"])
            assert got == timing_word(*timing)                  # reads back as written
        got, _ = await avalon_read(ctx, dut.bus, off["timing_min"])
        assert got == timing_word(mins["setup"], mins["pulse"], mins["hold"], mins["settle"])
        await avalon_write(ctx, dut.bus, off["ch1"], (-300) & 0xFFFF)
        # write edge, then the pending flag starts the sequence at the next edge
        # (the 2nd bus cycle): the waveform starts there.
        wave_len = len(expected_waveform(t, [1], {1: 0}))
        got = [(ctx.get(dut.pins.data), ctx.get(dut.pins.le), ctx.get(dut.pins.ldac))]
        got += await capture(ctx, dut, wave_len)
        assert got[:wave_len] == expected_waveform(t, [1], {1: 2048 - 300})
        assert got[wave_len][1:] == (0, 0)
        status, _ = await avalon_read(ctx, dut.bus, off["status"])
        assert status & masks(dut, "status")["busy"] == 0
        out, _ = await avalon_read(ctx, dut.bus, off["out1"])
        assert out == (2048 - 300) | (2048 - 300) << 16

    run(dut, tb)


def test_strobe_durations_meet_datasheet_in_ns():
    """Measure the default waveform in ns and compare with the latch figures."""
    dut = DAC()
    off = offsets(dut)

    async def tb(ctx):
        await avalon_write(ctx, dut.bus, off["ch0"], 123)
        wave = [(ctx.get(dut.pins.data), ctx.get(dut.pins.le), ctx.get(dut.pins.ldac))]
        wave += await capture(ctx, dut, 70)
        le = [w[1] & 1 for w in wave]
        ldac = [w[2] for w in wave]
        data_valid = next(i for i, w in enumerate(wave) if w[0] == 2048 + 123)
        le_rise = le.index(1)
        le_fall = le_rise + le[le_rise:].index(0)
        ldac_rise = ldac.index(1)
        ldac_fall = ldac_rise + ldac[ldac_rise:].index(0)
        L = LATCH_NS
        assert (le_fall - le_rise) * T_NS >= L["tw_le"] + MARGIN_NS
        assert (le_fall - data_valid) * T_NS >= L["tsu_le"] + MARGIN_NS
        assert all(w[0] == 2048 + 123 for w in wave[data_valid:])       # hold
        assert (ldac_rise - le_rise) * T_NS >= L["tpd_le_q"] + L["tsu_cp"] + MARGIN_NS
        assert (ldac_fall - ldac_rise) * T_NS >= L["tw_cp"] + MARGIN_NS

    run(dut, tb)


class Board:
    """The assumed board (the golden board model, :class:`hdl.model.dac.BoardLatches`:
    transparent first rank per channel, common LDAC second rank) on the sampled pins;
    ``changes`` records (cycle, channels whose converter code changed)."""

    def __init__(self, n=3):
        self.latches = BoardLatches(channels=n)
        self.changes = []

    @property
    def rank1(self):
        return self.latches.staged

    @property
    def rank2(self):
        return self.latches.codes

    def clock(self, cycle, data, le, ldac):
        before = self.latches.codes
        if self.latches.sample(cycle, data, le, ldac):
            changed = [c for c, code in enumerate(self.latches.codes) if code != before[c]]
            if changed:
                self.changes.append((cycle, changed))


def test_simultaneous_update_lands_in_one_cycle():
    dut = DAC()
    off = offsets(dut)
    board = Board()
    sim_mask = masks(dut, "ctrl")["sim"]
    upd_mask = masks(dut, "ctrl")["update"]
    pend = masks(dut, "status")["pending"]

    async def watch(ctx):
        cycle = 0
        async for _, _, d, le, ldac in ctx.tick().sample(dut.pins.data, dut.pins.le,
                                                         dut.pins.ldac):
            cycle += 1
            board.clock(cycle, d, le, ldac)

    async def tb(ctx):
        await avalon_write(ctx, dut.bus, off["ctrl"], sim_mask)
        for c, v in enumerate((100, -200, 2047)):
            await avalon_write(ctx, dut.bus, off[f"ch{c}"], v & 0xFFFF)
        await ctx.tick().repeat(50)
        assert board.changes == [] and board.rank1 == [2048] * 3    # only staged
        assert (await avalon_read(ctx, dut.bus, off["status"]))[0] & pend == pend
        await avalon_write(ctx, dut.bus, off["ctrl"], sim_mask | upd_mask)
        await ctx.tick().repeat(80)
        assert len(board.changes) == 1 and board.changes[0][1] == [0, 1, 2]
        assert board.rank2 == [2148, 1848, 4095]
        assert (await avalon_read(ctx, dut.bus, off["status"]))[0] == 0
        # Individual mode: one LDAC per written channel.
        await avalon_write(ctx, dut.bus, off["ctrl"], 0)
        await avalon_write(ctx, dut.bus, off["ch0"], 1)
        await avalon_write(ctx, dut.bus, off["ch2"], 2)
        await ctx.tick().repeat(200)
        assert [ch for _, ch in board.changes[1:]] == [[0], [2]]

    run(dut, tb, background=(watch,))


def test_saturation_flags_and_unipolar():
    dut = DAC(bipolar=False, channels=2)
    off = offsets(dut)
    sat = masks(dut, "status")["sat"]

    async def tb(ctx):
        await avalon_write(ctx, dut.bus, off["ch0"], (-7) & 0xFFFF)
        await avalon_write(ctx, dut.bus, off["ch1"], 4000)
        await ctx.tick().repeat(200)
        status, _ = await avalon_read(ctx, dut.bus, off["status"])
        assert status & sat == 0b01 << 8
        assert (await avalon_read(ctx, dut.bus, off["out0"]))[0] & 0xFFF == 0
        assert (await avalon_read(ctx, dut.bus, off["out1"]))[0] & 0xFFF == 4000
        assert (await avalon_read(ctx, dut.bus, off["ch0"]))[0] == (-7) & 0xFFFF

    run(dut, tb)


def test_force_safe_drives_zero_and_ignores_writes():
    dut = DAC()
    off = offsets(dut)
    board = Board()

    async def watch(ctx):
        cycle = 0
        async for _, _, d, le, ldac in ctx.tick().sample(dut.pins.data, dut.pins.le,
                                                         dut.pins.ldac):
            cycle += 1
            board.clock(cycle, d, le, ldac)

    async def tb(ctx):
        for c in range(3):
            await avalon_write(ctx, dut.bus, off[f"ch{c}"], 500 + c)
        await ctx.tick().repeat(250)
        assert board.rank2 == [2548, 2549, 2550]
        ctx.set(dut.force_safe, 1)
        for _ in range(20):
            await avalon_write(ctx, dut.bus, off["ch0"], 2000)
            await ctx.tick().repeat(5)
        assert board.rank2 == [2048] * 3
        status, _ = await avalon_read(ctx, dut.bus, off["status"])
        assert status == masks(dut, "status")["forced"]
        ctx.set(dut.force_safe, 0)
        await ctx.tick().repeat(100)
        assert board.rank2 == [2048] * 3

    run(dut, tb, background=(watch,))


def test_bad_parameters():
    with pytest.raises(ValueError, match="channels must be an integer in 1..4, not 5"):
        DAC(channels=5)
    with pytest.raises(ValueError, match="bipolar must be a bool"):
        DACModel(bipolar=1)
    with pytest.raises(ValueError, match="needs settle"):
        DAC(clock_hz=400_000_000)


# -- golden model ---------------------------------------------------------------

def random_ops(rng, off, n):
    ops = []
    for _ in range(n):
        r = rng.random()
        if r < 0.25:
            ops.append(("idle", rng.choice([1, 3, 10, rng.randrange(1, 120)])))
        elif r < 0.45:
            ops.append(("read", rng.randrange(16)))
        elif r < 0.50:
            ops.append(("set", "force_safe", int(rng.random() < 0.5)))
        elif r < 0.80:
            ops.append(("write", off[f"ch{rng.randrange(3)}"], rng.randrange(-3000, 3000) &
                        0xFFFF, rng.choice([0xF, 0xF, 0xF, 0x1, 0x2])))
        elif r < 0.92:
            ops.append(("write", off["ctrl"], rng.randrange(4), rng.choice([0xF, 0x1])))
        else:
            ops.append(("write", off["timing"], timing_word(rng.randrange(4),
                        rng.randrange(5), rng.randrange(3), rng.randrange(70)),
                        rng.choice([0xF, 0x5, 0x2])))
    return ops


@pytest.mark.parametrize("seed", [1, 2])
def test_model_matches_rtl(seed):
    dut = DAC()
    model = DACModel()
    ops = random_ops(random.Random(seed), offsets(dut), 220)
    rtl_events = []

    async def tb(ctx):
        pins = [(dut.pins.data, lambda: model.data), (dut.pins.le, lambda: model.le),
                (dut.pins.ldac, lambda: model.ldac)]
        await model_vs_rtl(ctx, dut, model, ops, pins=pins,
                           inputs={"force_safe": dut.force_safe})

    run(dut, tb)
    assert len(model.latch_events) > 0


@pytest.mark.parametrize("seed", range(4))
def test_model_tick_n_equals_n_ticks(seed):
    rng = random.Random(seed)
    off = {**{f"ch{c}": c for c in range(3)}, "ctrl": 4, "timing": 6}
    ops = random_ops(rng, off, 300)
    m = tick_equivalence(lambda: DACModel(), ops, seed)
    assert m.latch_events


def test_model_next_event_and_events():
    m = DACModel()
    assert m.next_event(1000) is None
    m.write(0, 100)
    m.tick(1)
    assert m.next_event(1000) == 1                   # data bus changes at the start edge
    m.tick(1)
    assert m.next_event(1000) == 1                   # LE rises after setup = 1 cycle
    m.tick(5)
    assert m.ldac == 1
    assert m.latch_events == [(7, 0, 2148), (7, 1, 2048), (7, 2, 2048)]
    m.tick(10**9)
    assert m.next_event(10**6) is None and m.cycle == 10**9 + 7
