"""Quadrature encoder (QEP) decoder IP, eQEP-class, N channels behind one bus port.

Ref: Texas Instruments, *TMS320x2833x, 2823x Enhanced Quadrature Encoder
Pulse (eQEP) Module Reference Guide*, SPRUG05A (2008) — the feature set this
core follows (decode modes, position counter with maximum, index latch,
unit timer and capture unit for velocity, watchdog, per-source interrupts).

Per channel: A, B and index inputs pass a two-flop synchronizer and a
digital glitch filter, then the decoder counts (x4, x2, x1 quadrature or
clock + direction) into a 32-bit position counter. See ``docs/qep.md`` for
the register reference in prose; the register layout (offsets, stride, bit
positions) comes from the description :mod:`hdl.spec.qep`; the golden model is
:mod:`hdl.model.qep`.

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

Channel register group (word offsets from ``CH_BASE + i*CH_STRIDE``)
-------------------------------------------------------------------
======== ========== ==========================================================
word     name       bitfields
======== ========== ==========================================================
0        ctrl       [1:0] mode (0 x4, 1 x2, 2 x1, 3 clock+dir), [2] inv,
                    [3] idx_edge (0 rising, 1 falling), [5:4] idx_rst (0 no,
                    1 every index, 2 first index), [6] max_en, [15:8] filt,
                    [18:16] ccps (capture clock 2^ccps), [23:20] upps
                    (unit position event every 2^upps edges, 0..11)
1        pos        [31:0] position (R)
2        load       [31:0] value loaded into the position (W)
3        max        [31:0] maximum position when max_en (RW)
4        idx_pos    [31:0] position latched at the index event (R)
5        status     [0] a [1] b [2] index (filtered), [3] dir, [4] idx_seen,
                    [5] stall (R)
6        flags      [9:0] ovf unf idx fidx perr ut cap cap_ovf cap_dir wd (RW1C)
7        irq_en     [9:0] interrupt enables (RW)
8        irq_force  [9:0] write 1 to set the flag (W)
9        cmd        [0] rearm the first-index logic, [1] clear perr_count (W)
10       perr_count [15:0] phase errors, saturating (R)
11       ut_period  [31:0] unit timer period in clocks, 0 = off (RW)
12       ut_pos     [31:0] position latched at the unit time-out (R)
13       ut_delta   [31:0] signed edge count of the last unit period (R)
14       cap_period [15:0] period, [16] ovf, [17] dchg (R)
15       wd_timeout [23:0] watchdog time-out in clocks, 0 = off (RW)
16       snap_pos   [31:0] position at the last snapshot (R)
17       snap_delta [31:0] ut_delta at the last snapshot (R)
18       snap_cap   [15:0] cap_period, [31:16] capture timer at the snapshot (R)
======== ========== ==========================================================

Global registers: ``info`` (channels, stride, channel base), ``snapshot``
(write bit 0: latch ``pos``, ``ut_delta`` and the capture unit of every
channel at the same edge), ``irq_pending`` (bit i: channel i has an enabled
flag set).
"""

from __future__ import annotations

from amaranth.hdl import Module, Signal, Mux, Cat, Const
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from .peripheral import Peripheral
from .regs import Register, Field, Access
from .spec import qep as L

__all__ = ["QEPPins", "QEPChannel", "QEP", "MAX_EDGE_RATE_PER_CLOCK"]

#: Counted edges per clock the decoder handles without loss (x4, filter <= 1).
MAX_EDGE_RATE_PER_CLOCK = 1


class QEPPins(wiring.PureInterface):
    """Encoder pins of an N-channel QEP block (bit i = channel i)."""

    class Signature(wiring.Signature):
        def __init__(self, channels):
            self.channels = channels
            super().__init__({"a": Out(channels), "b": Out(channels),
                              "index": Out(channels)})

        def create(self, *, path=None, src_loc_at=0):
            return QEPPins(self, path=path, src_loc_at=1 + src_loc_at)


def _check_channels(channels):
    if not isinstance(channels, int) or isinstance(channels, bool) or \
            not 1 <= channels <= L.MAX_CHANNELS:
        raise ValueError(f"QEP channels must be an integer in 1..{L.MAX_CHANNELS}, not "
                         f"{channels!r}")


class QEPChannel(wiring.Component):
    """One decoder channel without registers (the core logic; see the module
    docstring and :mod:`hdl.model.qep`, its golden model).

    Ports: raw pins ``a``, ``b``, ``index``; configuration ``ctrl``, ``max``,
    ``ut_period``, ``wd_timeout``; one-cycle commands ``load`` (with
    ``load_val``), ``snap``, ``rearm``, ``clr_perr``; register values out;
    ``events`` (one bit per flag of :data:`hdl.spec.qep.FLAGS`, pulsed in
    the cycle whose edge sets the flag).
    """

    def __init__(self):
        super().__init__({
            "a": In(1), "b": In(1), "index": In(1),
            "ctrl": In(32), "max": In(32), "ut_period": In(32), "wd_timeout": In(L.WD_W),
            "load": In(1), "load_val": In(32), "snap": In(1), "rearm": In(1),
            "clr_perr": In(1),
            "pos": Out(32), "idx_pos": Out(32), "status": Out(6),
            "perr_count": Out(L.PERR_W), "ut_pos": Out(32), "ut_delta": Out(32),
            "cap_period": Out(18), "snap_pos": Out(32), "snap_delta": Out(32),
            "snap_cap": Out(32), "events": Out(L.NFLAGS),
        })

    def _ctrl(self, name):
        shift, width = L.CTRL[name]
        return self.ctrl[shift:shift + width]

    @staticmethod
    def _filter(m, pin, n, name):
        s1 = Signal(name=f"{name}_s1")
        s2 = Signal(name=f"{name}_s2")
        out = Signal(name=f"{name}_f")
        cnt = Signal(L.FILT_W, name=f"{name}_fcnt")
        nxt = Signal(name=f"{name}_fnxt")
        m.d.sync += [s1.eq(pin), s2.eq(s1), out.eq(nxt)]
        m.d.comb += nxt.eq(out)
        with m.If(s2 == out):
            m.d.sync += cnt.eq(0)
        with m.Elif(cnt + 1 >= n):
            m.d.comb += nxt.eq(s2)
            m.d.sync += cnt.eq(0)
        with m.Else():
            m.d.sync += cnt.eq(cnt + 1)
        return out, nxt

    def elaborate(self, platform):
        m = Module()
        ev = {name: Signal(name=f"ev_{name}") for name in L.FLAGS}
        m.d.comb += self.events.eq(Cat(ev[name] for name in L.FLAGS))

        n = self._ctrl("filt")
        mode = self._ctrl("mode")
        inv = self._ctrl("inv")
        fa, na = self._filter(m, self.a, n, "a")
        fb, nb = self._filter(m, self.b, n, "b")
        fi, ni = self._filter(m, self.index, n, "i")
        ca, cb = Signal(), Signal()
        m.d.comb += [ca.eq(na != fa), cb.eq(nb != fb)]

        # -- decode
        count = Signal()
        up = Signal()
        with m.If(mode == L.MODE_DIR):
            m.d.comb += [count.eq(ca & na), up.eq(nb ^ inv)]
        with m.Else():
            m.d.comb += [ev["perr"].eq(ca & cb),
                         up.eq(Mux(ca, na != fb, nb == fa) ^ inv)]
            with m.If(ca ^ cb):
                with m.Switch(mode):
                    with m.Case(L.MODE_X4):
                        m.d.comb += count.eq(1)
                    with m.Case(L.MODE_X2):
                        m.d.comb += count.eq(ca)
                    with m.Default():            # MODE_X1 (MODE_DIR is decoded above)
                        m.d.comb += count.eq(ca & ~fb)

        # -- position counter with wrap
        pos = Signal(32)
        counted = Signal(32)
        max_en = self._ctrl("max_en")
        m.d.comb += counted.eq(pos)
        with m.If(count & up):
            with m.If(max_en):
                with m.If(pos >= self.max):
                    m.d.comb += [counted.eq(0), ev["ovf"].eq(1)]
                with m.Else():
                    m.d.comb += counted.eq(pos + 1)
            with m.Else():
                m.d.comb += [counted.eq(pos + 1), ev["ovf"].eq(pos == 0x7FFF_FFFF)]
        with m.Elif(count):
            with m.If(max_en):
                with m.If(pos == 0):
                    m.d.comb += [counted.eq(self.max), ev["unf"].eq(1)]
                with m.Else():
                    m.d.comb += counted.eq(pos - 1)
            with m.Else():
                m.d.comb += [counted.eq(pos - 1), ev["unf"].eq(pos == 0x8000_0000)]
        inc = Signal(32)     # +1, -1 or 0 as a 32-bit two's complement value
        m.d.comb += inc.eq(Mux(count, Mux(up, 1, 0xFFFF_FFFF), 0))

        # -- index
        idx_event = Signal()
        idx_seen = Signal()
        idx_reset = Signal()
        idx_rst = self._ctrl("idx_rst")
        m.d.comb += [
            idx_event.eq(Mux(self._ctrl("idx_edge"), fi & ~ni, ni & ~fi)),
            ev["idx"].eq(idx_event),
            ev["fidx"].eq(idx_event & ~idx_seen),
            idx_reset.eq(idx_event & ((idx_rst == 1) | ((idx_rst == 2) & ~idx_seen))),
        ]
        m.d.sync += idx_seen.eq(~self.rearm & (idx_seen | idx_event))
        idx_pos = Signal(32)
        with m.If(idx_event):
            m.d.sync += idx_pos.eq(counted)
        with m.If(self.load):
            m.d.sync += pos.eq(self.load_val)
        with m.Elif(idx_reset):
            m.d.sync += pos.eq(0)
        with m.Else():
            m.d.sync += pos.eq(counted)

        # -- unit timer
        ut_cnt = Signal(32)
        acc = Signal(32)
        ut_pos = Signal(32)
        ut_delta = Signal(32)
        acc_inc = Signal(32)
        m.d.comb += acc_inc.eq(acc + inc)
        with m.If(self.ut_period == 0):
            m.d.sync += [ut_cnt.eq(0), acc.eq(acc_inc)]
        with m.Elif(ut_cnt + 1 >= self.ut_period):
            m.d.comb += ev["ut"].eq(1)
            m.d.sync += [ut_cnt.eq(0), ut_pos.eq(counted), ut_delta.eq(acc_inc), acc.eq(0)]
        with m.Else():
            m.d.sync += [ut_cnt.eq(ut_cnt + 1), acc.eq(acc_inc)]

        # -- capture unit
        dir_ = Signal()
        upc = Signal(L.UPC_W)
        pre = Signal(L.PRE_W)
        timer = Signal(L.CAP_W)
        cdir = Signal()
        cap_period = Signal(L.CAP_W)
        cap_povf = Signal()
        cap_pdchg = Signal()
        dchg_now = Signal()
        uev = Signal()
        tick = Signal()
        pmask = Signal(L.PRE_W)
        m.d.comb += [
            dchg_now.eq(count & (up != dir_)),
            pmask.eq((Const(1, L.PRE_W + 1) << self._ctrl("ccps")) - 1),
            tick.eq((pre & pmask) == pmask),
        ]
        with m.If(count):
            m.d.sync += dir_.eq(up)
            with m.If(upc + 1 >= (Const(1, 16) << self._ctrl("upps"))):
                m.d.comb += uev.eq(1)
                m.d.sync += upc.eq(0)
            with m.Else():
                m.d.sync += upc.eq(upc + 1)
        with m.If(uev):
            m.d.comb += [ev["cap"].eq(1), ev["cap_dir"].eq(cdir | dchg_now)]
            m.d.sync += [cap_period.eq(timer), cap_povf.eq(timer == L.CAP_MAX),
                         cap_pdchg.eq(cdir | dchg_now), cdir.eq(0),
                         timer.eq(pmask == 0), pre.eq(1)]
        with m.Else():
            with m.If(dchg_now):
                m.d.sync += cdir.eq(1)
            with m.If(tick & (timer != L.CAP_MAX)):
                m.d.sync += timer.eq(timer + 1)
                m.d.comb += ev["cap_ovf"].eq(timer == L.CAP_MAX - 1)
            m.d.sync += pre.eq(pre + 1)

        # -- watchdog
        wd = Signal(L.WD_W)
        stall = Signal()
        m.d.comb += stall.eq((self.wd_timeout != 0) & (wd >= self.wd_timeout))
        with m.If(ca | cb):
            m.d.sync += wd.eq(0)
        with m.Elif((self.wd_timeout != 0) & (wd < self.wd_timeout)):
            m.d.sync += wd.eq(wd + 1)
            m.d.comb += ev["wd"].eq(wd + 1 == self.wd_timeout)

        # -- phase-error counter (saturating)
        perr_count = Signal(L.PERR_W)
        pc = Signal(L.PERR_W)
        m.d.comb += pc.eq(Mux(self.clr_perr, 0, perr_count))
        m.d.sync += perr_count.eq(Mux(ev["perr"] & (pc != L.PERR_MAX), pc + 1, pc))

        # -- snapshot: the values a read in this cycle returns
        snap_pos = Signal(32)
        snap_delta = Signal(32)
        snap_cap = Signal(32)
        with m.If(self.snap):
            m.d.sync += [snap_pos.eq(pos), snap_delta.eq(ut_delta),
                         snap_cap.eq(Cat(cap_period, timer))]

        m.d.comb += [
            self.pos.eq(pos), self.idx_pos.eq(idx_pos),
            self.status.eq(Cat(fa, fb, fi, dir_, idx_seen, stall)),
            self.perr_count.eq(perr_count), self.ut_pos.eq(ut_pos),
            self.ut_delta.eq(ut_delta),
            self.cap_period.eq(Cat(cap_period, cap_povf, cap_pdchg)),
            self.snap_pos.eq(snap_pos), self.snap_delta.eq(snap_delta),
            self.snap_cap.eq(snap_cap),
        ]
        return m


def _f(name, spec, access, desc, *, reset=0, signed=False):
    shift, width = spec
    return Field(name, width, access, reset=reset, desc=desc, shift=shift, signed=signed)


_FLAG_DESC = {
    "ovf": "position counted up past the maximum (or past 2^31-1)",
    "unf": "position counted down past 0 (or past -2^31)",
    "idx": "index event",
    "fidx": "first index event since reset or rearm",
    "perr": "phase error: A and B changed in the same sample",
    "ut": "unit time-out: ut_pos and ut_delta latched",
    "cap": "unit position event: cap_period latched",
    "cap_ovf": "capture timer reached 0xFFFF (saturated)",
    "cap_dir": "direction changed between two unit position events",
    "wd": "watchdog: no A/B edge within wd_timeout clocks",
}


def _flag_fields(access, what):
    return [Field(name, 1, access, desc=f"{what}: {_FLAG_DESC[name]}", shift=i)
            for i, name in enumerate(L.FLAGS)]


def _channel_registers(k):
    o = L.CH_BASE + L.CH_STRIDE * k
    R, RW, RW1C, W = Access.R, Access.RW, Access.RW1C, Access.W
    C = L.CTRL

    def reg(name, desc, fields):
        return Register(f"ch{k}_{name}", f"Channel {k}: {desc}", fields,
                        offset=o + L.CH_REGS[name])
    return [
        reg("ctrl", "decoder, index, filter and capture configuration", [
            _f("mode", C["mode"], RW, "decode mode: 0 x4 quadrature, 1 x2 (A edges), "
               "2 x1 (A edges with B low), 3 clock (A rising) + direction (B)"),
            _f("inv", C["inv"], RW, "invert the counting direction"),
            _f("idx_edge", C["idx_edge"], RW, "index event on 0 rising, 1 falling edge"),
            _f("idx_rst", C["idx_rst"], RW, "reset position on index: 0 never, 1 every "
               "index, 2 first index only, 3 never"),
            _f("max_en", C["max_en"], RW, "count 0..max and wrap (else 32-bit signed)"),
            _f("filt", C["filt"], RW, "glitch filter: accept a change after filt equal "
               "samples (0, 1: no filtering)"),
            _f("ccps", C["ccps"], RW, "capture timer clock = clk / 2^ccps"),
            _f("upps", C["upps"], RW, "unit position event every 2^upps counted edges "
               "(0..11)"),
        ]),
        reg("pos", "position counter", [Field("value", 32, R, desc="position", signed=True)]),
        reg("load", "load the position counter", [
            Field("value", 32, W, desc="new position (an edge in the same cycle is "
                  "not counted into it)", signed=True)]),
        reg("max", "maximum position (max_en)", [
            Field("value", 32, RW, desc="position counts 0..max, wraps both ways")]),
        reg("idx_pos", "position latched at the index event", [
            Field("value", 32, R, desc="position at the last index event (before any "
                  "reset-on-index)", signed=True)]),
        reg("status", "live status", [
            _f("a", L.STATUS["a"], R, "filtered A"),
            _f("b", L.STATUS["b"], R, "filtered B"),
            _f("index", L.STATUS["index"], R, "filtered index"),
            _f("dir", L.STATUS["dir"], R, "direction of the last counted edge (1 up)"),
            _f("idx_seen", L.STATUS["idx_seen"], R, "an index event occurred since reset "
               "or rearm"),
            _f("stall", L.STATUS["stall"], R, "watchdog expired and no A/B edge since"),
        ]),
        reg("flags", "interrupt flags (write 1 to clear)", _flag_fields(RW1C, "flag")),
        reg("irq_en", "interrupt enables", _flag_fields(RW, "enable")),
        reg("irq_force", "force interrupt flags", _flag_fields(W, "write 1 to set")),
        reg("cmd", "commands", [
            _f("rearm", L.CMD["rearm"], W, "clear idx_seen: the next index is first again"),
            _f("clr_perr", L.CMD["clr_perr"], W, "clear perr_count"),
        ]),
        reg("perr_count", "phase errors counted (saturates at 0xFFFF)", [
            Field("value", L.PERR_W, R, desc="illegal transitions since clear")]),
        reg("ut_period", "unit timer period", [
            Field("value", 32, RW, desc="unit time-out every value clocks (0 = off)")]),
        reg("ut_pos", "position latched at the unit time-out", [
            Field("value", 32, R, desc="position at the last unit time-out", signed=True)]),
        reg("ut_delta", "edges counted in the last unit period", [
            Field("value", 32, R, desc="signed sum of the counted edges of the last unit "
                  "period (high-speed velocity)", signed=True)]),
        reg("cap_period", "capture unit: period between unit position events", [
            _f("period", L.CAP_PERIOD["period"], R, "capture timer ticks between the last "
               "two unit position events (low-speed velocity)"),
            _f("ovf", L.CAP_PERIOD["ovf"], R, "the timer saturated in that period"),
            _f("dchg", L.CAP_PERIOD["dchg"], R, "the direction changed in that period"),
        ]),
        reg("wd_timeout", "watchdog time-out", [
            Field("value", L.WD_W, RW, desc="flag wd when no A/B edge for value clocks "
                  "(0 = off)")]),
        reg("snap_pos", "position at the last snapshot", [
            Field("value", 32, R, desc="pos latched by snapshot", signed=True)]),
        reg("snap_delta", "ut_delta at the last snapshot", [
            Field("value", 32, R, desc="ut_delta latched by snapshot", signed=True)]),
        reg("snap_cap", "capture unit at the last snapshot", [
            _f("period", L.SNAP_CAP["period"], R, "cap_period.period latched by snapshot"),
            _f("timer", L.SNAP_CAP["timer"], R, "capture timer latched by snapshot"),
        ]),
    ]


class QEP(Peripheral):
    """eQEP-class quadrature encoder decoder with ``channels`` channels.

    Parameters
    ----------
    name : str
        Instance name.
    channels : int
        Number of channels, 1..8.

    Registers: global ``info``, ``snapshot``, ``irq_pending`` first, then one
    group per channel (``ch<i>_<reg>``) at word offset
    ``CH_BASE + i * CH_STRIDE``; see the module docstring and ``docs/qep.md``.
    The maximum counted edge rate is one edge per clock (50 M edges/s at
    50 MHz in x4 with filt <= 1).

    Attributes
    ----------
    pins : QEPPins (``a``, ``b``, ``index``: bit i = channel i), inputs.
    irq : Out(1), high while any channel has an enabled flag set.
    """

    kind = "qep"
    desc = "Quadrature encoder decoder (eQEP-class): position, index, velocity, watchdog"

    def __init__(self, *, name="qep", channels=3):
        _check_channels(channels)
        self.channels = channels
        regs = [
            Register("info", "Block geometry", [
                _f("channels", L.INFO["channels"], Access.R, "number of channels"),
                _f("stride", L.INFO["stride"], Access.R, "bytes between channel groups"),
                _f("ch_base", L.INFO["ch_base"], Access.R, "byte offset of channel 0"),
            ], offset=L.GLOBAL_REGS["info"]),
            Register("snapshot", "Coherent snapshot of all channels", [
                Field("latch", 1, Access.W, desc="write 1: latch pos, ut_delta and the "
                      "capture unit of every channel at the same edge")],
                offset=L.GLOBAL_REGS["snapshot"]),
            Register("irq_pending", "Channels with an enabled flag set", [
                Field("channels", channels, Access.R, desc="bit i: channel i interrupts")],
                offset=L.GLOBAL_REGS["irq_pending"]),
        ]
        for k in range(channels):
            regs += _channel_registers(k)
        super().__init__(name=name, registers=regs, members={
            "pins": In(QEPPins.Signature(channels)), "irq": Out(1)})
        self.cores = [QEPChannel() for _ in range(channels)]

    def elaborate(self, platform):
        m = super().elaborate(platform)
        bank = self.bank
        m.d.comb += [
            bank["info"]["channels"].r_data.eq(self.channels),
            bank["info"]["stride"].r_data.eq(L.CH_STRIDE * 4),
            bank["info"]["ch_base"].r_data.eq(L.CH_BASE * 4),
        ]
        snap = bank["snapshot"]["latch"]
        pending = []
        for k, core in enumerate(self.cores):
            m.submodules[f"ch{k}"] = core

            def r(name):
                return bank[f"ch{k}_{name}"]
            ctrl = r("ctrl")
            m.d.comb += [
                core.a.eq(self.pins.a[k]), core.b.eq(self.pins.b[k]),
                core.index.eq(self.pins.index[k]),
            ]
            cv = Signal(32, name=f"ch{k}_ctrl_value")
            for fname, (shift, width) in L.CTRL.items():
                m.d.comb += cv[shift:shift + width].eq(ctrl[fname].data)
            flags = Cat(r("flags")[f].data for f in L.FLAGS)
            en = Cat(r("irq_en")[f].data for f in L.FLAGS)
            m.d.comb += [
                core.ctrl.eq(cv),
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
            for i, fname in enumerate(L.STATUS):
                m.d.comb += r("status")[fname].r_data.eq(core.status[i])
            m.d.comb += [
                r("cap_period")["period"].r_data.eq(core.cap_period[:16]),
                r("cap_period")["ovf"].r_data.eq(core.cap_period[16]),
                r("cap_period")["dchg"].r_data.eq(core.cap_period[17]),
                r("snap_cap")["period"].r_data.eq(core.snap_cap[:16]),
                r("snap_cap")["timer"].r_data.eq(core.snap_cap[16:]),
            ]
            for i, fname in enumerate(L.FLAGS):
                force = r("irq_force")[fname]
                m.d.comb += r("flags")[fname].set.eq(core.events[i] |
                                                     (force.w_stb & force.w_data))
            p = Signal(name=f"ch{k}_pending")
            m.d.comb += p.eq((flags & en).any())
            pending.append(p)
        m.d.comb += [bank["irq_pending"]["channels"].r_data.eq(Cat(*pending)),
                     self.irq.eq(Cat(*pending).any())]
        return m
