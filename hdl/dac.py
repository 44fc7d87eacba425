"""Interface to three AD7541 12-bit multiplying DACs through two-rank board latches.

Ref: Analog Devices, AD7541 "CMOS 12-Bit Monolithic Multiplying DAC" data
sheet — specification table (digital inputs TTL/CMOS compatible, VIH 2.4 V /
VIL 0.8 V at VDD = +15 V; propagation delay ~100 ns; output current settling
time 1.0 us max to 0.01 % of FSR) and the "bipolar operation" application
circuit (offset-binary code, second op-amp with a ±VREF offset). The AD7541
has NO input latch: its 12 data inputs act directly on the R-2R ladder.
Latch timing: Nexperia 74HCT573 (octal transparent latch) and 74HCT574
(octal D flip-flop) data sheets, VCC = 4.5 V, worst case over -40..+125 °C
(figures in :data:`LATCH_NS`; check them against the data sheet of the part
fitted — see docs/dac.md).

Board circuit assumed (docs/dac.md has the drawing)
---------------------------------------------------
One shared 12-bit data bus ``dac__data`` from the FPGA feeds, per channel, a
first-rank transparent latch (2 × 74HCT573, 12 of 16 bits used) whose LE is
the channel's ``dac__le[c]`` (active high; data captured on LE falling). Each
first-rank output feeds a second-rank register (2 × 74HCT574) in front of the
channel's AD7541; the three second ranks share one clock, ``dac__ldac``
(rising edge). Staging the channels one after the other on the shared bus and
then pulsing ``ldac`` once makes all three converters change in the same
cycle. The '573/'574 run at 5 V; HCT inputs accept the FPGA's 3.3 V LVTTL
levels and their 5 V outputs meet the AD7541's VIH = 2.4 V.

Update sequence (one per update; channels in the update set in index order)
---------------------------------------------------------------------------
per channel: SETUP (data on the bus, all LE low) ``setup`` cycles → PULSE
(``le[c]`` high) ``pulse`` cycles → HOLD (LE low, data held) ``hold`` cycles;
then GAP ``setup`` cycles → LDAC (``ldac`` high) ``pulse`` cycles → SETTLE
``settle`` cycles (busy, converter settling) → idle. Values programmed below
the minimum derived from the latch and DAC timing (:func:`min_cycles`) are
clamped to it; the ``timing`` register reads back what was written and
``timing_min`` gives the minimums.

The minimums at clock period T (``MARGIN_NS`` covers FPGA output skew and
board delay):

* pulse  ≥ tW(LE) and tW(CP) + margin;
* hold   ≥ th(D→LE) + margin;
* setup  ≥ 1 and such that setup + pulse ≥ tsu(D→LE) + margin and
  pulse + hold + setup (LE rise → LDAC rise) ≥ tpd(LE→Q) + tsu(D→CP) + margin;
* settle such that pulse + settle (LDAC rise → idle) ≥ tpd(CP→Q) + tS(AD7541)
  + margin.

At 50 MHz: setup 1, pulse 2, hold 1, settle 51 cycles (docs/dac.md).
"""

from __future__ import annotations

from amaranth.hdl import Signal, Mux
from amaranth.lib import wiring, enum
from amaranth.lib.wiring import In, Out

from .peripheral import Peripheral
from .regs import Register, Field, Access

__all__ = ["DACPins", "DAC", "LATCH_NS", "MARGIN_NS", "min_cycles", "to_code", "zero_code",
           "BITS"]

# The data-sheet figures and the pure conversions live in the core's
# description (no Amaranth there), so the models and the RTL share one source.
from .spec.dac import BITS, LATCH_NS, MARGIN_NS, min_cycles, to_code, zero_code  # noqa: E402


class DACPins(wiring.Signature):
    """Board pins of the DAC interface (peripheral's view: all outputs).

    Members: ``data`` (12, shared bus), ``le`` (one first-rank latch enable
    per channel, active high), ``ldac`` (common second-rank clock, rising edge).
    """

    def __init__(self, channels):
        super().__init__({"data": Out(BITS), "le": Out(channels), "ldac": Out(1)})


class _Phase(enum.Enum, shape=3):
    IDLE = 0
    SETUP = 1
    PULSE = 2
    HOLD = 3
    GAP = 4
    LDAC = 5
    SETTLE = 6


class DAC(Peripheral):
    """AD7541 × N interface with per-channel code registers and simultaneous update.

    Parameters
    ----------
    name : str
    channels : int
        Number of converters, 1..4 (the robot has 3).
    bipolar : bool
        Offset-binary bipolar output (True, the board's circuit) or unipolar.
    clock_hz : int
        System clock, to derive the minimum (and default) strobe timing.

    Registers (word offsets, channel c)
    -----------------------------------
    c     ``ch<c>``      bits 15:0 ``value`` (RW, signed): requested output,
                         two's complement LSBs of the converter (bipolar
                         -2048..2047, unipolar 0..4095; out of range saturates).
                         A write marks the channel pending.
    4     ``ctrl``       bit 0 ``sim`` (RW): simultaneous mode — writes only stage,
                         ``update`` launches one sequence for every pending
                         channel with one common LDAC; bit 1 ``update`` (W).
    5     ``status``     bit 0 ``busy`` (R): a sequence (incl. settling) is in
                         progress; bit 1 ``forced`` (R): force_safe is active;
                         bits 4+c ``pending`` (R): channel c written, not yet
                         sent; bits 8+c ``sat`` (R): channel c's request
                         saturated.
    6     ``timing``     bits 3:0 ``setup``, 7:4 ``pulse``, 11:8 ``hold``, 23:16
                         ``settle`` (RW, cycles; below the minimum → clamped).
    7     ``timing_min`` same layout (R): the minimums at this clock.
    8+c   ``out<c>``     bits 11:0 ``code`` (R): code in the converter (second
                         rank, after the last LDAC); bits 27:16 ``staged`` (R):
                         code in the first-rank latch.

    Members
    -------
    pins : Out(DACPins)
    force_safe : In(1)
        While high every channel is driven to the 0 V code (a sequence of all
        channels with the zero code is run as soon as the sequencer is idle),
        code writes no longer mark channels pending, and pending ones are
        dropped. After it falls the outputs stay at 0 V until written again.
    """

    kind = "dac"
    desc = "AD7541 12-bit DAC interface: two-rank latches, shared data bus, common LDAC"

    def __init__(self, *, name="dac", channels=3, bipolar=True, clock_hz=50_000_000):
        if not isinstance(channels, int) or not 1 <= channels <= 4:
            raise ValueError(f"DAC channels must be an integer in 1..4, not {channels!r}")
        if not isinstance(bipolar, bool):
            raise ValueError(f"DAC bipolar must be a bool, not {bipolar!r}")
        mins = min_cycles(clock_hz)
        for k, lim in (("setup", 15), ("pulse", 15), ("hold", 15), ("settle", 255)):
            if mins[k] > lim:
                raise ValueError(f"DAC clock_hz {clock_hz!r} needs {k} = {mins[k]} cycles, "
                                 f"more than the field holds ({lim})")
        self.channels = channels
        self.bipolar = bipolar
        self.clock_hz = clock_hz
        self.mins = mins

        def timing_fields(access, reset):
            return [Field("setup", 4, access, reset=reset["setup"] if reset else 0, shift=0,
                          desc="Data set-up cycles before LE (and before LDAC)"),
                    Field("pulse", 4, access, reset=reset["pulse"] if reset else 0, shift=4,
                          desc="LE and LDAC high cycles"),
                    Field("hold", 4, access, reset=reset["hold"] if reset else 0, shift=8,
                          desc="Data hold cycles after LE falls"),
                    Field("settle", 8, access, reset=reset["settle"] if reset else 0,
                          shift=16, desc="Settling cycles after LDAC (busy)")]

        regs = [Register(f"ch{c}", f"Channel {c} requested output (signed LSBs; a write "
                         f"sends it, or stages it in simultaneous mode)",
                         [Field("value", 16, Access.RW, signed=True,
                                desc="Requested code, two's complement")], offset=c)
                for c in range(channels)]
        regs += [
            Register("ctrl", "Update mode and simultaneous-update command",
                     [Field("sim", 1, Access.RW,
                            desc="Simultaneous mode: writes stage, update sends all"),
                      Field("update", 1, Access.W,
                            desc="Write 1: send every pending channel with one LDAC")],
                     offset=4),
            Register("status", "Sequencer and channel status",
                     [Field("busy", 1, Access.R, shift=0,
                            desc="Update sequence or settling in progress"),
                      Field("forced", 1, Access.R, shift=1,
                            desc="force_safe active (watchdog fault): outputs at 0 V"),
                      Field("pending", channels, Access.R, shift=4,
                            desc="Channel written, not yet sent"),
                      Field("sat", channels, Access.R, shift=8,
                            desc="Channel's request is out of range (saturated)")],
                     offset=5),
            Register("timing", "Strobe timing in cycles (values below timing_min are "
                     "clamped)", timing_fields(Access.RW, mins), offset=6),
            Register("timing_min", "Minimum strobe timing at this clock (latch and DAC "
                     "data-sheet figures)", timing_fields(Access.R, None), offset=7),
        ]
        regs += [Register(f"out{c}", f"Channel {c} codes in the board latches",
                          [Field("code", BITS, Access.R, shift=0,
                                 desc="Code in the converter (after the last LDAC)"),
                           Field("staged", BITS, Access.R, shift=16,
                                 desc="Code in the first-rank latch")], offset=8 + c)
                 for c in range(channels)]
        super().__init__(name=name, registers=regs, members={
            "pins": Out(DACPins(channels)),
            "force_safe": In(1),
        })

    def elaborate(self, platform):
        m = super().elaborate(platform)
        r = self.bank
        n = self.channels
        lo, hi = ((-(1 << (BITS - 1)), (1 << (BITS - 1)) - 1) if self.bipolar
                  else (0, (1 << BITS) - 1))
        zero = zero_code(self.bipolar)

        # Requested value -> code and saturation, per channel (combinational).
        codes = []
        sat = Signal(n)
        for c in range(n):
            v = r[f"ch{c}"]["value"].data.as_signed()
            code = Signal(BITS, name=f"code{c}")
            with m.If(v < lo):
                m.d.comb += [code.eq(0), sat[c].eq(1)]
            with m.Elif(v > hi):
                m.d.comb += [code.eq((1 << BITS) - 1), sat[c].eq(1)]
            with m.Else():
                m.d.comb += code.eq(v - lo if self.bipolar else v)
            codes.append(code)

        def select(items, idx):
            """items[idx] as a mux chain (an Array would give an incomplete case)."""
            out = items[0]
            for c in range(1, len(items)):
                out = Mux(idx == c, items[c], out)
            return out

        # Effective timing (clamped to the minimums).
        eff = {}
        for k in ("setup", "pulse", "hold", "settle"):
            raw = r["timing"][k].data
            e = Signal.like(raw, name=f"{k}_eff")
            m.d.comb += e.eq(Mux(raw < self.mins[k], self.mins[k], raw))
            eff[k] = e
            m.d.comb += r["timing_min"][k].r_data.eq(self.mins[k])

        phase = Signal(_Phase)
        cnt = Signal(8)
        ch = Signal(range(n))
        rem = Signal(n)          # channels still to stage after ``ch``
        pending = Signal(n)
        update_req = Signal()
        safe_done = Signal()
        seq_forced = Signal()
        data = Signal(BITS)
        le = Signal(n)
        ldac = Signal()
        staged = [Signal(BITS, init=zero, name=f"staged{c}") for c in range(n)]
        out = [Signal(BITS, init=zero, name=f"out{c}") for c in range(n)]
        forced = self.force_safe

        def lowest(mask):
            """(index, mask without that bit) of the lowest set bit."""
            idx = Signal(range(n), name="lowest_idx")
            rest = Signal(n, name="lowest_rest")
            m.d.comb += rest.eq(mask)
            for c in reversed(range(n)):
                with m.If(mask[c]):
                    m.d.comb += [idx.eq(c), rest.eq(mask & ~(1 << c))]
            return idx, rest

        def source(c):
            return Mux(forced, zero, select(codes, c))

        # Pending channels and the update request.
        written = Signal(n)
        for c in range(n):
            m.d.comb += written[c].eq(r[f"ch{c}"]["value"].w_stb)
        update_cmd = r["ctrl"]["update"].w_stb & r["ctrl"]["update"].w_data
        sim = r["ctrl"]["sim"].data

        start_mask = Signal(n)
        start = Signal()
        start_forced = Signal()
        # Plain expressions (continuous assignments in Verilog): an always block
        # whose inputs stay constant is never evaluated by Icarus, leaving X.
        idle = phase == _Phase.IDLE
        m.d.comb += [
            start_forced.eq(idle & forced & ~safe_done),
            start.eq(start_forced | (idle & ~forced & pending.any() & (~sim | update_req))),
            start_mask.eq(Mux(start_forced, (1 << n) - 1, Mux(start, pending, 0))),
        ]
        first, first_rest = lowest(start_mask)
        nxt, nxt_rest = lowest(rem)

        taken = Mux(start & ~start_forced, start_mask, 0)
        with m.If(forced):
            m.d.sync += [pending.eq(0), update_req.eq(0)]
        with m.Else():
            m.d.sync += pending.eq((pending & ~taken) | written)
            with m.If(update_cmd):
                m.d.sync += update_req.eq(1)
            with m.Elif((phase == _Phase.IDLE) & (start | ~pending.any() | ~sim)):
                m.d.sync += update_req.eq(0)
        with m.If(~forced):
            m.d.sync += safe_done.eq(0)

        with m.If(phase == _Phase.IDLE):
            with m.If(start):
                m.d.sync += [phase.eq(_Phase.SETUP), cnt.eq(eff["setup"] - 1),
                             ch.eq(first), rem.eq(first_rest),
                             data.eq(source(first)), seq_forced.eq(start_forced)]
        with m.Elif(phase == _Phase.SETUP):
            with m.If(cnt == 0):
                m.d.sync += [phase.eq(_Phase.PULSE), cnt.eq(eff["pulse"] - 1),
                             le.eq(1 << ch)]
            with m.Else():
                m.d.sync += cnt.eq(cnt - 1)
        with m.Elif(phase == _Phase.PULSE):
            with m.If(cnt == 0):
                m.d.sync += [phase.eq(_Phase.HOLD), cnt.eq(eff["hold"] - 1), le.eq(0)]
                for c in range(n):
                    with m.If(ch == c):
                        m.d.sync += staged[c].eq(data)
            with m.Else():
                m.d.sync += cnt.eq(cnt - 1)
        with m.Elif(phase == _Phase.HOLD):
            with m.If(cnt == 0):
                with m.If(rem.any()):
                    m.d.sync += [phase.eq(_Phase.SETUP), cnt.eq(eff["setup"] - 1),
                                 ch.eq(nxt), rem.eq(nxt_rest), data.eq(source(nxt))]
                with m.Else():
                    m.d.sync += [phase.eq(_Phase.GAP), cnt.eq(eff["setup"] - 1)]
            with m.Else():
                m.d.sync += cnt.eq(cnt - 1)
        with m.Elif(phase == _Phase.GAP):
            with m.If(cnt == 0):
                m.d.sync += [phase.eq(_Phase.LDAC), cnt.eq(eff["pulse"] - 1),
                             ldac.eq(1)]
                m.d.sync += [out[c].eq(staged[c]) for c in range(n)]
                with m.If(seq_forced & forced):
                    m.d.sync += safe_done.eq(1)
            with m.Else():
                m.d.sync += cnt.eq(cnt - 1)
        with m.Elif(phase == _Phase.LDAC):
            with m.If(cnt == 0):
                m.d.sync += [phase.eq(_Phase.SETTLE), cnt.eq(eff["settle"] - 1),
                             ldac.eq(0)]
            with m.Else():
                m.d.sync += cnt.eq(cnt - 1)
        with m.Else():   # SETTLE (and unused encodings)
            with m.If(cnt == 0):
                m.d.sync += phase.eq(_Phase.IDLE)
            with m.Else():
                m.d.sync += cnt.eq(cnt - 1)

        m.d.comb += [
            self.pins.data.eq(data),
            self.pins.le.eq(le),
            self.pins.ldac.eq(ldac),
            r["status"]["busy"].r_data.eq(phase != _Phase.IDLE),
            r["status"]["forced"].r_data.eq(forced),
            r["status"]["pending"].r_data.eq(pending),
            r["status"]["sat"].r_data.eq(sat),
        ]
        for c in range(n):
            m.d.comb += [r[f"out{c}"]["code"].r_data.eq(out[c]),
                         r[f"out{c}"]["staged"].r_data.eq(staged[c])]
        return m
