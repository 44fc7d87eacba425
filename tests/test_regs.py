"""Register banks from placed hdl.spec registers: placement, per-action logic,
coherent wide reads, event managers, bad input."""

import pytest
from amaranth.hdl import Module, Signal
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from hdl import avalon
from hdl.regs import RegisterBank, EventManager, ACTION_LOGIC
from hdl.spec.base import (Register, Field, Access, Action, EventSource, event_registers,
                           place, wide)
from hdl.sim import avalon_read, avalon_write
from hdlsim import run


def placed(*items, name="p"):
    return place(name, items)[0]


def bank(*items, **kw):
    b = RegisterBank(name="p", registers=placed(*items), **kw)
    b._MustUse__silence = True
    return b


def word(b, reg):
    """Word address of register ``reg`` on the bank's own (word-addressed) port."""
    return b[reg].register.offset


def test_bank_takes_the_placement_as_it_is():
    b = bank(Register("a", "", [Field("x", 4, "RW"), Field("y", 3, Access.R)]),
             Register("b", "", [Field("z", 1, "RW1C", shift=31)], offset=4),
             Register("c", "", [Field("w", 32, "R")]))
    assert b.registers == tuple(placed(
        Register("a", "", [Field("x", 4, "RW"), Field("y", 3, Access.R)]),
        Register("b", "", [Field("z", 1, "RW1C", shift=31)], offset=4),
        Register("c", "", [Field("w", 32, "R")])))
    assert [(r.name, r.offset) for r in b.registers] == [("a", 0), ("b", 4), ("c", 5)]
    assert b.span == 32     # 6 words round up to an 8-word window
    assert bank(Register("a", "", [Field("x", 1, "R")]), addr_width=4).span == 64


def test_field_ports_follow_the_action_table():
    b = bank(Register("a", "", [Field(a.value.lower(), 3, a, shift=4 * i)
                                for i, a in enumerate(Access.ALL)]))
    assert set(ACTION_LOGIC) == {type(a) for a in Access.ALL}
    for a in Access.ALL:
        fp = b["a"][a.value.lower()]
        for port in ACTION_LOGIC[type(a)].ports:
            assert isinstance(getattr(fp, port), Signal)
        assert (fp.readback is None) == (not a.readable)
    assert b["a"]["rw"].data.init == 0


def test_unknown_action_is_rejected():
    class Toggle(Action):
        value = "W1T"
    with pytest.raises(TypeError, match=r"no register-bank logic for access action "
                                        r"Access\.W1T"):
        bank(Register("a", "", [Field("x", 1, Toggle())]))


def test_registers_by_path():
    from hdl.spec.base import RegisterArray
    b = bank(RegisterArray("ch", 2, 4, [Register("ctrl", "", [Field("v", 8, "RW")]),
                                        Register("pos", "", [Field("v", 32, "R")])]))
    assert b["ch", 1, "pos"] is b["ch1_pos"]
    assert word(b, ("ch", 1, "pos")) == 5
    with pytest.raises(KeyError, match=r"Peripheral 'p' has no register \('ch', 2, 'pos'\)"):
        b["ch", 2, "pos"]


@pytest.mark.parametrize("regs, exc, message", [
    ([Register("a", "", [Field("x", 1, "R")])], ValueError,
     r"Peripheral 'p': register 'a' is not placed \(its offset is None\); place the "
     r"registers with hdl\.spec\.base\.place\(\) or take them from a Core"),
    ([Register("a", "", [Field("x", 1, "R")], offset=0)], ValueError,
     r"Peripheral 'p': register 'a' is not placed \(the shift of fields \['x'\] is None\)"),
    (["a"], TypeError, r"Peripheral 'p': expected a placed hdl\.spec Register, not 'a'"),
    ([], ValueError, r"Peripheral 'p': no registers"),
    ([Register("a", "", [Field("x", 1, "R", shift=0)], offset=2),
      Register("b", "", [Field("y", 1, "R", shift=0)], offset=2)],
     ValueError, r"Peripheral 'p': register 'b' at word offset 2 overlaps register 'a'"),
])
def test_bank_rejects_unplaced_or_colliding_registers(regs, exc, message):
    with pytest.raises(exc, match=message):
        RegisterBank(name="p", registers=regs)


def test_bank_rejects_a_window_too_small():
    regs = placed(Register("a", "", [Field("x", 1, "R")], offset=5))
    with pytest.raises(ValueError, match=r"Peripheral 'p': addr_width must be an integer >= 3 "
                                         r"\(the registers span 6 words\), not 2"):
        RegisterBank(name="p", registers=regs, addr_width=2)


@pytest.mark.parametrize("regs, message", [
    ([Register("a", "", [Field("x", 1, "R")]), Register("a", "", [Field("y", 1, "R")])],
     r"Peripheral 'p': duplicate register name 'a'"),
    ([Register("a", "", [Field("x", 1, "R"), Field("x", 1, "R")])],
     r"Register p\.a: duplicate field name 'x'"),
    ([Register("a", "", [Field("x", 20, "R"), Field("y", 13, "R")])],
     r"Register p\.a: field 'y' \(bits 32:20\) overflows the 32-bit register"),
    ([Register("a", "", [Field("x", 8, "R"), Field("y", 8, "R", shift=4)])],
     r"Register p\.a: field 'y' \(bits 11:4\) overlaps another field"),
    ([Register("a", "", [Field("x", 1, "R")], shadow_of="nope")],
     r"register 'a' is a shadow of unknown register 'nope'"),
])
def test_placement_rejects_bad_declarations(regs, message):
    with pytest.raises(ValueError, match=message):
        place("p", regs)


def test_wide_value_reads_coherently():
    """Reading _lo latches _hi, so a counter crossing 2**32 reads consistently."""
    b = RegisterBank(name="p", registers=placed(*wide("count", "64-bit counter", 64)))
    lo, hi = b["count_lo"]["value"], b["count_hi"]["value"]
    got = []

    async def counter(ctx):
        value = 0xFFFF_FFF0
        while True:
            ctx.set(lo.r_data, value & 0xFFFF_FFFF)
            ctx.set(hi.r_data, value >> 32)
            await ctx.tick()
            value += 1

    async def tb(ctx):
        for _ in range(12):
            low, _ = await avalon_read(ctx, b.bus, word(b, "count_lo"))
            high, _ = await avalon_read(ctx, b.bus, word(b, "count_hi"))
            got.append((high << 32) | low)

    run(b, tb, background=(counter,))
    # Reads are 2 cycles each: 4 cycles per pair; values strictly increase and
    # the 2**32 crossing never produces a torn value.
    assert all(b - a == 4 for a, b in zip(got, got[1:]))
    assert got[0] < 1 << 32 < got[-1]


def test_write_to_read_only_field_is_ignored():
    b = RegisterBank(name="p", registers=placed(Register("a", "", [Field("x", 8, "R"),
                                                                   Field("y", 8, "RW")])))
    got = []

    async def tb(ctx):
        ctx.set(b["a"]["x"].r_data, 0x42)
        await avalon_write(ctx, b.bus, word(b, "a"), 0xFFFF)
        got.append((await avalon_read(ctx, b.bus, word(b, "a")))[0])

    run(b, tb)
    x, y = b["a"].register["x"], b["a"].register["y"]
    assert got == [(0x42 << x.shift) | y.mask]


# -- event managers -----------------------------------------------------------------------
SOURCES = (EventSource("done", "transfer done"), EventSource("err", "error"),
           EventSource("ovf", "overflow"))


class EventCore(wiring.Component):
    """A bank with one group of event registers and its EventManager."""

    def __init__(self):
        self.bank = RegisterBank(name="ev", registers=placed(
            *event_registers(SOURCES, prefix="x_"), name="ev"))
        super().__init__({"bus": In(avalon.Signature(
                              addr_width=self.bank.bus.signature.addr_width)),
                          "trigger": In(len(SOURCES)), "irq": Out(1)})

    def elaborate(self, platform):
        m = Module()
        m.submodules.bank = self.bank
        wiring.connect(m, wiring.flipped(self.bus), self.bank.bus)
        events = EventManager(self.bank, SOURCES, prefix="x_", name="x_irq")
        m.d.comb += self.irq.eq(events.elaborate(m, self.trigger))
        return m


def test_event_manager_sets_forces_clears_and_raises_irq():
    dut = EventCore()
    out = {}
    bit = {s.name: 1 << i for i, s in enumerate(SOURCES)}

    def w(name):
        return word(dut.bank, f"x_{name}")

    async def tb(ctx):
        ctx.set(dut.trigger, bit["err"])
        await ctx.tick()
        ctx.set(dut.trigger, 0)
        out["flags"], _ = await avalon_read(ctx, dut.bus, w("flags"))
        out["irq_disabled"] = ctx.get(dut.irq)
        await avalon_write(ctx, dut.bus, w("irq_en"), bit["err"] | bit["ovf"])
        out["irq_enabled"] = ctx.get(dut.irq)
        await avalon_write(ctx, dut.bus, w("irq_force"), bit["ovf"] | bit["done"])
        out["forced"], _ = await avalon_read(ctx, dut.bus, w("flags"))
        out["force_reads"], _ = await avalon_read(ctx, dut.bus, w("irq_force"))
        await avalon_write(ctx, dut.bus, w("flags"), bit["err"] | bit["ovf"])
        out["cleared"], _ = await avalon_read(ctx, dut.bus, w("flags"))
        out["irq_after_clear"] = ctx.get(dut.irq)
        # a trigger at the edge of a clear wins
        ctx.set(dut.trigger, bit["err"])
        await avalon_write(ctx, dut.bus, w("flags"), bit["err"])
        ctx.set(dut.trigger, 0)
        out["set_wins"], _ = await avalon_read(ctx, dut.bus, w("flags"))

    run(dut, tb)
    assert out["flags"] == bit["err"] and not out["irq_disabled"]
    assert out["irq_enabled"]
    assert out["forced"] == bit["err"] | bit["ovf"] | bit["done"]
    assert out["force_reads"] == 0
    assert out["cleared"] == bit["done"] and not out["irq_after_clear"]
    assert out["set_wins"] == bit["done"] | bit["err"]


def test_event_manager_checks_the_registers_against_the_sources():
    b = RegisterBank(name="ev", registers=placed(*event_registers(SOURCES)))
    b._MustUse__silence = True
    with pytest.raises(ValueError, match=r"EventManager: register 'flags' has fields "
                                         r"\['done', 'err', 'ovf'\], expected the sources "
                                         r"\['done', 'err'\]"):
        EventManager(b, SOURCES[:2])
