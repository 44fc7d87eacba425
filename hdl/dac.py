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
from amaranth.lib import enum

from .peripheral import Peripheral, PinSignature
from .spec import dac as spec
# The data-sheet figures and the pure conversions are part of the description
# (no Amaranth there): the RTL, the golden model and the firmware share them.
from .spec.dac import BITS, LATCH_NS, MARGIN_NS, min_cycles, to_code, zero_code

__all__ = ["DACPins", "DAC", "LATCH_NS", "MARGIN_NS", "min_cycles", "to_code", "zero_code",
           "BITS"]


def DACPins(channels):
    """Board pins of the DAC interface (peripheral's view: all outputs), from
    :func:`hdl.spec.dac.describe`: ``data`` (shared bus), ``le`` (one
    first-rank latch enable per channel, active high), ``ldac`` (common
    second-rank clock, rising edge)."""
    return PinSignature(spec.describe(channels=channels).pins)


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
    **params
        Those of :func:`hdl.spec.dac.describe`: ``channels`` (converters; the
        robot has 3), ``bipolar`` (offset-binary bipolar output, the board's
        circuit, or unipolar), ``clock_hz`` (to derive the minimum and
        default strobe timing).

    Registers: :mod:`hdl.spec.dac` (reference: ``build/registers.md``):
    per channel ``ch`` (requested value; a write marks the channel pending)
    and ``out`` (codes in the two latch ranks), ``ctrl`` (simultaneous mode,
    update command), ``status``, ``timing`` (values below the minimum are
    clamped) and ``timing_min`` (the minimums at this clock, the fields'
    declared ``reset``).

    Members
    -------
    pins : Out(DACPins)
    force_safe : In(1)
        While high every channel is driven to the 0 V code (a sequence of all
        channels with the zero code is run as soon as the sequencer is idle),
        code writes no longer mark channels pending, and pending ones are
        dropped. After it falls the outputs stay at 0 V until written again.
    """

    def __init__(self, *, name="dac", **params):
        super().__init__(spec.describe(**params), name=name)
        self.channels = self.core.params["channels"]
        self.bipolar = self.core.params["bipolar"]
        self.clock_hz = self.core.params["clock_hz"]
        #: minimum strobe counts: the ``timing_min`` fields' declared values
        self.mins = {f.name: f.reset for f in self.bank["timing_min"].register.fields}

    def elaborate(self, platform):
        m = super().elaborate(platform)
        r = self.bank
        n = self.channels
        lo, hi = spec.request_range(self.bipolar)
        zero = zero_code(self.bipolar)

        # Requested value -> code and saturation, per channel (combinational).
        codes = []
        sat = Signal(n)
        for c in range(n):
            v = r["ch", c]["value"].data.as_signed()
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
        for k in self.mins:
            raw = r["timing"][k].data
            e = Signal.like(raw, name=f"{k}_eff")
            m.d.comb += e.eq(Mux(raw < self.mins[k], self.mins[k], raw))
            eff[k] = e
            m.d.comb += r["timing_min"][k].r_data.eq(self.mins[k])

        phase = Signal(_Phase)
        cnt = Signal(max(len(e) for e in eff.values()), name="cnt")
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
            m.d.comb += written[c].eq(r["ch", c]["value"].w_stb)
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
            m.d.comb += [r["out", c]["code"].r_data.eq(out[c]),
                         r["out", c]["staged"].r_data.eq(staged[c])]
        return m
