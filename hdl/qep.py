"""Quadrature encoder (QEP) decoder IP, eQEP-class, N channels behind one bus port.

Ref: Texas Instruments, *TMS320x2833x, 2823x Enhanced Quadrature Encoder
Pulse (eQEP) Module Reference Guide*, SPRUG05A (2008) — the feature set this
core follows (decode modes, position counter with maximum, index latch,
unit timer and capture unit for velocity, watchdog, per-source interrupts).

Per channel: A, B and index inputs pass a two-flop synchronizer and a
digital glitch filter, then the decoder counts (x4, x2, x1 quadrature or
clock + direction) into a 32-bit position counter. See ``docs/qep.md`` for
the register reference in prose; the register layout (offsets, stride, bit
positions, widths) comes from the description :mod:`hdl.spec.qep`; the golden
model is :mod:`hdl.model.qep`.

Timing and maximum edge rate
----------------------------
A pin change reaches the decoder three edges after it is applied (two
synchronizer flops, then the filter register; with ``filt`` = 0 or 1 the
filter passes every change at its first sample). The decoder looks at one
sample of A and B per clock, so it counts **one quadrature transition per
clock cycle**: at 50 MHz up to 50 M counted edges/s in x4 (12.5 M lines/s)
when consecutive A/B transitions are at least one clock apart. Two
transitions within one sample (A and B changing together) are an illegal
transition: the phase-error flag and counter record it and the position is
left unchanged. With the filter at ``N`` >= 2 every level of A and B must
last ``N`` samples, so transitions must be ``ceil(N/2)`` clocks apart.
For asynchronous real-world signals allow a margin of one more clock
(sampling uncertainty): 25 M edges/s at 50 MHz.

Registers
---------
Declared once in :mod:`hdl.spec.qep` (global ``info``, ``snapshot``,
``irq_pending``, then one group per channel, the array ``ch``, with the
event registers of :data:`hdl.spec.qep.EVENTS`); the reference with every
offset and field is the generated ``build/registers.md``, the prose is
``docs/qep.md``. This module takes every field position, width and
constant from there.
"""

from __future__ import annotations

from amaranth.hdl import Module, Signal, Mux, Cat, Const
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from .peripheral import Peripheral, PinSignature
from .regs import EventManager
from .spec import qep as spec
from .spec.base import DATA_WIDTH
from .spec.qep import EVENTS, FLAGS, MODES, FILT_W, PERR_W, WD_W, CAP_W, PRE_W, UPC_W

__all__ = ["QEPPins", "QEPChannel", "QEP", "MAX_EDGE_RATE_PER_CLOCK", "decode",
           "count_position"]

#: Counted edges per clock the decoder handles without loss (x4, filter <= 1).
MAX_EDGE_RATE_PER_CLOCK = 1


def QEPPins(channels):
    """Encoder pins of an N-channel QEP block (bit i = channel i), from
    :func:`hdl.spec.qep.describe`: inputs ``a``, ``b``, ``index``."""
    return PinSignature(spec.describe(channels=channels).pins)


def _channel_group():
    """The channel register group as described: member name -> Register (channel 0)."""
    core = spec.describe(channels=1)
    return {r.path[2]: r for r in core.registers if r.path[:2] == ("ch", 0)}


#: member name -> placed Register of channel 0 (field shifts and widths)
CH = _channel_group()


def _width(reg):
    """Bits up to the highest field of a register."""
    return max(f.shift + f.width for f in reg.fields)


def _pack(reg, **values):
    """The fields' ``values`` (by field name) as the register's bits, LSB first."""
    names = sorted(values)
    if names != sorted(f.name for f in reg.fields):
        raise ValueError(f"QEP: register {reg.name!r} has fields "
                         f"{sorted(f.name for f in reg.fields)}, not {names}")
    parts, at = [], 0
    for f in sorted(reg.fields, key=lambda f: f.shift):
        if f.shift > at:
            parts.append(Const(0, f.shift - at))
        parts.append(values[f.name])
        at = f.shift + f.width
    return Cat(*parts)


def decode(m, mode, inv, ca, cb, na, nb, fa, fb, perr):
    """The decoder (every decode mode of ``ctrl.mode``): from the filters' outputs
    before (``fa``, ``fb``) and after (``na``, ``nb``) this edge and their changes
    ``ca``, ``cb``, the signals ``(count, up)``; drives ``perr`` (A and B changed
    together in a quadrature mode). One step of :class:`QEPChannel` and of
    :class:`hdl.qep_tdm.QEPTDM`."""
    count = Signal(name="count")
    up = Signal(name="up")
    with m.If(mode == MODES["dir"]):
        m.d.comb += [count.eq(ca & na), up.eq(nb ^ inv)]
    with m.Else():
        m.d.comb += [perr.eq(ca & cb), up.eq(Mux(ca, na != fb, nb == fa) ^ inv)]
        with m.If(ca ^ cb):
            with m.Switch(mode):
                with m.Case(MODES["x4"]):
                    m.d.comb += count.eq(1)
                with m.Case(MODES["x2"]):
                    m.d.comb += count.eq(ca)
                with m.Default():            # x1 (dir is decoded above)
                    m.d.comb += count.eq(ca & ~fb)
    return count, up


def count_position(m, pos, max_, max_en, count, up, ovf, unf):
    """The position counter's next value with its wraps: one adder (``pos +
    inc``, ``inc`` = +1, -1 or 0) and the two wrap cases of ``max_en``; returns
    ``(inc, counted)`` and drives the events ``ovf``, ``unf``. One step of
    :class:`QEPChannel` and of :class:`hdl.qep_tdm.QEPTDM`."""
    width = len(pos)
    inc = Signal(width, name="inc")     # +1, -1 or 0 in two's complement
    counted = Signal(width, name="counted")
    m.d.comb += inc.eq(Mux(count, Mux(up, 1, (1 << width) - 1), 0))
    at_max, at_zero = Signal(), Signal()
    m.d.comb += [at_max.eq(pos >= max_), at_zero.eq(pos == 0)]
    wrap_up = count & up & max_en & at_max
    wrap_dn = count & ~up & max_en & at_zero
    step = Signal(width, name="step")       # pos + inc
    # The signed wraps from the sign bits of pos and pos + inc: counting up
    # from 2^31 - 1 is the one step that turns the sign bit on, counting
    # down from -2^31 the one that turns it off (no 32-bit compares).
    sign, step_sign = pos[width - 1], step[width - 1]
    m.d.comb += [
        step.eq((pos + inc)[:width]),
        counted.eq(Mux(wrap_up, 0, Mux(wrap_dn, max_, step))),
        ovf.eq(count & up & Mux(max_en, at_max, ~sign & step_sign)),
        unf.eq(count & ~up & Mux(max_en, at_zero, sign & ~step_sign)),
    ]
    return inc, counted


class QEPChannel(wiring.Component):
    """One decoder channel without registers (the core logic; see the module
    docstring and :class:`hdl.model.qep.QEPChannelModel`, its golden model).

    Ports: raw pins ``a``, ``b``, ``index``; configuration ``ctrl``, ``max``,
    ``ut_period``, ``wd_timeout``, and ``filt_next`` (``ctrl.filt`` as it is
    after this edge's write, for the filters' decision a cycle ahead); one-cycle commands ``load`` (with
    ``load_val``), ``snap``, ``rearm``, ``clr_perr``; register values out;
    ``events`` (one bit per source of :data:`hdl.spec.qep.EVENTS`, pulsed in
    the cycle whose edge sets the flag). Every port is as wide as the
    register (or field) of the channel group :data:`CH` it feeds or reads;
    ``ctrl`` (the register word), ``status``, ``cap_period`` and ``snap_cap``
    carry the fields at their register positions.
    """

    def __init__(self):
        def value(name):
            return CH[name]["value"].width
        super().__init__({
            "a": In(1), "b": In(1), "index": In(1),
            "ctrl": In(DATA_WIDTH), "filt_next": In(CH["ctrl"]["filt"].width),
            "max": In(value("max")),
            "ut_period": In(value("ut_period")), "wd_timeout": In(value("wd_timeout")),
            "load": In(1), "load_val": In(value("load")), "snap": In(1), "rearm": In(1),
            "clr_perr": In(1),
            "pos": Out(value("pos")), "idx_pos": Out(value("idx_pos")),
            "status": Out(_width(CH["status"])),
            "perr_count": Out(value("perr_count")), "ut_pos": Out(value("ut_pos")),
            "ut_delta": Out(value("ut_delta")),
            "cap_period": Out(_width(CH["cap_period"])), "snap_pos": Out(value("snap_pos")),
            "snap_delta": Out(value("snap_delta")),
            "snap_cap": Out(_width(CH["snap_cap"])), "events": Out(len(EVENTS)),
        })

    def _ctrl(self, name):
        f = CH["ctrl"][name]
        return self.ctrl[f.shift:f.shift + f.width]

    @staticmethod
    def _filter(m, pin, n_less, name):
        """Synchronizer and glitch filter of one input; returns its output
        ``out`` and ``nxt``, the output after this cycle's edge.

        A change of the synchronized input ``s2`` is accepted when
        ``cnt + 1 >= n`` (``n`` = ``ctrl.filt`` of the cycle). ``nxt`` is a
        flip-flop that makes that decision a cycle ahead, from what ``s2``,
        ``out`` and ``cnt`` become at this edge and ``n_less`` = max(n - 1, 0)
        of the next cycle's ``n`` (``cnt + 1 >= n`` is ``cnt >= n_less``), so the
        decoder and the 32-bit adders behind it start from flip-flops, not from
        the filter's compare.
        """
        s1 = Signal(name=f"{name}_s1")
        s2 = Signal(name=f"{name}_s2")
        out = Signal(name=f"{name}_f")
        cnt = Signal(FILT_W, name=f"{name}_fcnt")
        nxt = Signal(name=f"{name}_fnxt")
        cnt_next = Signal(FILT_W, name=f"{name}_fcnt_next")
        # the count restarts when the input equals the output or the change is accepted
        m.d.comb += cnt_next.eq(Mux((s2 == out) | (nxt != out), 0, cnt + 1))
        m.d.sync += [s1.eq(pin), s2.eq(s1), out.eq(nxt), cnt.eq(cnt_next),
                     nxt.eq(Mux((s1 != nxt) & (cnt_next >= n_less), s1, nxt))]
        return out, nxt

    def elaborate(self, platform):
        m = Module()
        ev = {name: Signal(name=f"ev_{name}") for name in FLAGS}
        m.d.comb += self.events.eq(Cat(ev[name] for name in FLAGS))

        mode = self._ctrl("mode")
        inv = self._ctrl("inv")
        # the next cycle's filter length less one (0 and 1: no filtering), for all three
        n_less = Signal(FILT_W, name="filt_less")
        m.d.comb += n_less.eq(Mux(self.filt_next == 0, 0, self.filt_next - 1))
        fa, na = self._filter(m, self.a, n_less, "a")
        fb, nb = self._filter(m, self.b, n_less, "b")
        fi, ni = self._filter(m, self.index, n_less, "i")
        ca, cb = Signal(), Signal()
        m.d.comb += [ca.eq(na != fa), cb.eq(nb != fb)]

        count, up = decode(m, mode, inv, ca, cb, na, nb, fa, fb, ev["perr"])
        pos = Signal(len(self.pos), name="pos")
        inc, counted = count_position(m, pos, self.max, self._ctrl("max_en"), count, up,
                                      ev["ovf"], ev["unf"])

        # -- index
        idx_event = Signal()
        idx_seen = Signal()
        idx_reset = Signal()
        idx_rst = self._ctrl("idx_rst")
        on = CH["ctrl"]["idx_rst"].enum
        # the 1-bit idx_edge selects by its named values
        edge = {v: {"rising": ni & ~fi, "falling": fi & ~ni}[k]
                for k, v in CH["ctrl"]["idx_edge"].enum.items()}
        m.d.comb += [
            idx_event.eq(Mux(self._ctrl("idx_edge"), edge[1], edge[0])),
            ev["idx"].eq(idx_event),
            ev["fidx"].eq(idx_event & ~idx_seen),
            idx_reset.eq(idx_event & ((idx_rst == on["every"]) |
                                      ((idx_rst == on["first"]) & ~idx_seen))),
        ]
        m.d.sync += idx_seen.eq(~self.rearm & (idx_seen | idx_event))
        idx_pos = Signal(len(self.idx_pos), name="idx_pos")
        with m.If(idx_event):
            m.d.sync += idx_pos.eq(counted)
        with m.If(self.load):
            m.d.sync += pos.eq(self.load_val)
        with m.Elif(idx_reset):
            m.d.sync += pos.eq(0)
        with m.Else():
            m.d.sync += pos.eq(counted)

        # -- unit timer
        ut_cnt = Signal(len(self.ut_period), name="ut_cnt")
        acc = Signal(len(self.ut_delta), name="acc")
        ut_pos = Signal(len(self.ut_pos), name="ut_pos")
        ut_delta = Signal(len(self.ut_delta), name="ut_delta")
        acc_inc = Signal(len(self.ut_delta), name="acc_inc")
        # count and up come from flip-flops (the filters decide a cycle ahead),
        # so one adder acc + inc is no longer the long path it was
        m.d.comb += acc_inc.eq((acc + inc)[:len(acc)])
        with m.If(self.ut_period == 0):
            m.d.sync += [ut_cnt.eq(0), acc.eq(acc_inc)]
        with m.Elif(ut_cnt + 1 >= self.ut_period):
            m.d.comb += ev["ut"].eq(1)
            m.d.sync += [ut_cnt.eq(0), ut_pos.eq(counted), ut_delta.eq(acc_inc), acc.eq(0)]
        with m.Else():
            m.d.sync += [ut_cnt.eq(ut_cnt + 1), acc.eq(acc_inc)]

        # -- capture unit
        dir_ = Signal()
        dir_known = Signal()    # a counted edge since reset: dir_ holds a real direction
        cap_max = (1 << CAP_W) - 1
        upc = Signal(UPC_W)
        pre = Signal(PRE_W)
        timer = Signal(CAP_W)
        cdir = Signal()
        cap_period = Signal(CAP_W)
        cap_povf = Signal()
        cap_pdchg = Signal()
        dchg_now = Signal()
        uev = Signal()
        tick = Signal()
        pmask = Signal(PRE_W)
        m.d.comb += [
            # a direction change needs a known previous direction: the first
            # counted edge after reset is none, whichever way it goes
            dchg_now.eq(count & dir_known & (up != dir_)),
            pmask.eq((Const(1, PRE_W + 1) << self._ctrl("ccps")) - 1),
            tick.eq((pre & pmask) == pmask),
        ]
        with m.If(count):
            m.d.sync += [dir_.eq(up), dir_known.eq(1)]
            # 1 << upps for every value of the field: 2^width bits hold 1 << (2^width - 1)
            upps = self._ctrl("upps")
            with m.If(upc + 1 >= (Const(1, 1 << len(upps)) << upps)):
                m.d.comb += uev.eq(1)
                m.d.sync += upc.eq(0)
            with m.Else():
                m.d.sync += upc.eq(upc + 1)
        with m.If(uev):
            m.d.comb += [ev["cap"].eq(1), ev["cap_dir"].eq(cdir | dchg_now)]
            m.d.sync += [cap_period.eq(timer), cap_povf.eq(timer == cap_max),
                         cap_pdchg.eq(cdir | dchg_now), cdir.eq(0),
                         timer.eq(pmask == 0), pre.eq(1)]
        with m.Else():
            with m.If(dchg_now):
                m.d.sync += cdir.eq(1)
            with m.If(tick & (timer != cap_max)):
                m.d.sync += timer.eq(timer + 1)
                m.d.comb += ev["cap_ovf"].eq(timer == cap_max - 1)
            m.d.sync += pre.eq(pre + 1)

        # -- watchdog
        wd = Signal(WD_W)
        stall = Signal()
        m.d.comb += stall.eq((self.wd_timeout != 0) & (wd >= self.wd_timeout))
        with m.If(ca | cb):
            m.d.sync += wd.eq(0)
        with m.Elif((self.wd_timeout != 0) & (wd < self.wd_timeout)):
            m.d.sync += wd.eq(wd + 1)
            m.d.comb += ev["wd"].eq(wd + 1 == self.wd_timeout)

        # -- phase-error counter (saturating)
        perr_max = (1 << PERR_W) - 1
        perr_count = Signal(PERR_W)
        pc = Signal(PERR_W)
        m.d.comb += pc.eq(Mux(self.clr_perr, 0, perr_count))
        m.d.sync += perr_count.eq(Mux(ev["perr"] & (pc != perr_max), pc + 1, pc))

        # -- snapshot: the values a read in this cycle returns
        snap_pos = Signal(len(self.snap_pos), name="snap_pos")
        snap_delta = Signal(len(self.snap_delta), name="snap_delta")
        snap_cap = Signal(len(self.snap_cap), name="snap_cap")
        with m.If(self.snap):
            m.d.sync += [snap_pos.eq(pos), snap_delta.eq(ut_delta),
                         snap_cap.eq(_pack(CH["snap_cap"], period=cap_period, timer=timer))]

        m.d.comb += [
            self.pos.eq(pos), self.idx_pos.eq(idx_pos),
            self.status.eq(_pack(CH["status"], a=fa, b=fb, index=fi, dir=dir_,
                                 idx_seen=idx_seen, stall=stall)),
            self.perr_count.eq(perr_count), self.ut_pos.eq(ut_pos),
            self.ut_delta.eq(ut_delta),
            self.cap_period.eq(_pack(CH["cap_period"], period=cap_period, ovf=cap_povf,
                                     dchg=cap_pdchg)),
            self.snap_pos.eq(snap_pos), self.snap_delta.eq(snap_delta),
            self.snap_cap.eq(snap_cap),
        ]
        return m


class QEP(Peripheral):
    """eQEP-class quadrature encoder decoder with ``channels`` channels.

    Parameters
    ----------
    name : str
        Instance name.
    **params
        Those of :func:`hdl.spec.qep.describe` (``channels``).

    Registers: :func:`hdl.spec.qep.describe` (global ``info``, ``snapshot``,
    ``irq_pending``, then the channel array ``ch``; reference:
    ``build/registers.md``). Each channel's event registers are one
    :class:`hdl.regs.EventManager`. The maximum counted edge rate is one edge
    per clock (50 M edges/s at 50 MHz in x4 with filt <= 1).

    Attributes
    ----------
    pins : QEPPins (``a``, ``b``, ``index``: bit i = channel i), inputs.
    irq : Out(1), high while any channel has an enabled flag set.
    """

    def __init__(self, *, name="qep", tdm=False, **params):
        if tdm is not False:
            raise ValueError(f"QEP is the block with a datapath per channel (tdm=False), not "
                             f"tdm={tdm!r}: hdl.qep_tdm.QEPTDM is the other")
        super().__init__(spec.describe(tdm=False, **params), name=name)
        self.channels = self.core.params["channels"]
        self.cores = [QEPChannel() for _ in range(self.channels)]

    def elaborate(self, platform):
        m = super().elaborate(platform)
        bank = self.bank
        self.drive_constants(m, "info")
        snap = bank["snapshot"]["latch"]
        pending = []
        for k, core in enumerate(self.cores):
            m.submodules[f"ch{k}"] = core

            def r(name):
                return bank["ch", k, name]
            ctrl = r("ctrl")
            m.d.comb += [
                core.a.eq(self.pins.a[k]), core.b.eq(self.pins.b[k]),
                core.index.eq(self.pins.index[k]),
            ]
            cv = Signal(len(core.ctrl), name=f"ch{k}_ctrl_value")
            for f in ctrl.register.fields:
                m.d.comb += cv[f.shift:f.shift + f.width].eq(ctrl[f.name].data)
            events = EventManager(bank, EVENTS, prefix=f"ch{k}_", name=f"ch{k}_pending")
            m.d.comb += [
                core.ctrl.eq(cv), core.filt_next.eq(ctrl["filt"].next),
                core.max.eq(r("max")["value"].data),
                core.ut_period.eq(r("ut_period")["value"].data),
                core.wd_timeout.eq(r("wd_timeout")["value"].data),
                core.load.eq(r("load")["value"].w_stb),
                core.load_val.eq(r("load")["value"].w_data),
                core.snap.eq(snap.w_stb & snap.w_data),
                core.rearm.eq(r("cmd")["rearm"].w_stb & r("cmd")["rearm"].w_data),
                core.clr_perr.eq(r("cmd")["clr_perr"].w_stb & r("cmd")["clr_perr"].w_data),
                r("pos")["value"].r_data.eq(core.pos),
                r("idx_pos")["value"].r_data.eq(core.idx_pos),
                r("perr_count")["value"].r_data.eq(core.perr_count),
                r("ut_pos")["value"].r_data.eq(core.ut_pos),
                r("ut_delta")["value"].r_data.eq(core.ut_delta),
                r("snap_pos")["value"].r_data.eq(core.snap_pos),
                r("snap_delta")["value"].r_data.eq(core.snap_delta),
            ]
            for reg, value in (("status", core.status), ("cap_period", core.cap_period),
                               ("snap_cap", core.snap_cap)):
                for f in r(reg).register.fields:
                    m.d.comb += r(reg)[f.name].r_data.eq(value[f.shift:f.shift + f.width])
            pending.append(events.elaborate(m, core.events))
        m.d.comb += [bank["irq_pending"]["channels"].r_data.eq(Cat(*pending)),
                     self.irq.eq(Cat(*pending).any())]
        return m
