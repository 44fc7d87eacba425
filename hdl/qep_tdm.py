"""The QEP block with one time-multiplexed channel datapath (issue 16's small
QEP; its golden model is ``hdl/model/csrc/qep_tdm.cpp``,
:class:`hdl.model.qep.QEPTDMModel`, and tests/test_qep_tdm.py ties the two
cycle for cycle).

The register map is :mod:`hdl.spec.qep`'s, unchanged, and so is the eQEP
feature set of :mod:`hdl.qep`. What changes is time:

Steps
    The block has ``P = max(N, 2)`` phases (``N`` channels); channel ``k`` is
    *stepped* in the cycles ``c`` with ``c % P == k``. A step does what one
    clock edge does in :mod:`hdl.qep`: the pins are sampled once a step (each
    still passes a two-flop synchronizer at the full clock), the filters count
    samples (a change is accepted after ``filt`` equal samples, ``filt`` x
    ``P`` clocks), the unit timer and the watchdog count ``P`` clocks a step,
    the capture prescaler one step (capture clock = clk / (P x 2^ccps)). The
    unit timer keeps the remainder: its time-outs are ``ut_period`` clocks
    apart on average, each at the first step at or after it. At most one
    counted edge a step (50 M / P edges/s at 50 MHz).
Pipeline
    A step is two stages: the filters decide in the cycle before the step, on
    that cycle's sample, and the rest of the channel in the step's cycle,
    from flip-flops (the filter compare is not in series with the 32-bit
    adders).
Storage
    The channels' live state that reads return or the filters use is a ring of
    flip-flops that rotates one channel a cycle (``ring[0]`` is the channel
    stepped, ``ring[1]`` the next; no multiplexer selects the state). The rest
    of the live state (:data:`SLOW_FIELDS`), the configuration (``ctrl``,
    ``max``, ``ut_period``, ``wd_timeout``; twice: the datapath's copy,
    fetched a cycle ahead, and the bus's) and the latched registers
    (``idx_pos``, ``ut_pos``, the snapshot) are in block RAM, an entry per
    channel. No memory is read and written at one address in one cycle, so
    none needs collision logic (``no_rw_check``); ``tests/test_qep_tdm.py``
    checks it every cycle.
Bus
    Two cycles a transfer when it does not wait, as the register bank's.
    A read of a channel register waits until its channel is next (0 .. P - 1
    cycles), and a read of a snapshot register also while its channel's
    snapshot is pending; it returns the state after the edges before its
    sampling cycle. A write to ``load`` waits for its channel's step cycle and
    loads at that step (the whole word: a write with fewer byte lanes loads
    nothing). Other writes (configuration, ``cmd``, ``snapshot``) that sample
    in cycle ``c`` act at the channel's steps in cycles ``>= c + 2``
    (``filt``: at the filter stages in cycles ``>= c + 2``); ``flags``,
    ``irq_en``, ``irq_force`` at the write's edge, as the event manager's.
    After reset the block clears its configuration and slow-field memories,
    ``4 N + 2`` cycles with ``waitrequest`` held; a latched register reads 0
    until its channel first latches it (a valid bit per channel).
"""

from __future__ import annotations

from amaranth.hdl import Module, Signal, Mux, Cat, Const
from amaranth.lib import data
from amaranth.lib.memory import Memory

from . import avalon
from .peripheral import Peripheral
from .qep import CH, _pack, _width, decode, count_position
from .spec import qep as spec
from .spec.base import DATA_WIDTH
from .spec.qep import (FLAGS, FILT_W, PERR_W, WD_W, CAP_W, PRE_W, UPC_W, UT_W,
                       CH_BASE, CH_STRIDE, CH_REGS, GLOBAL_REGS)

__all__ = ["QEPTDM", "LIVE"]

#: the position's width; the bus's byte lane
POS_W = CH["pos"]["value"].width
LANE = DATA_WIDTH // avalon.Signature(addr_width=1).members["byteenable"].shape

#: A channel's live state (one ring slot). ``ca``/``cb``/``ci`` and ``na``/``nb``/
#: ``ni``: the filters' decision for the coming step (accepted change, new output).
#: ``wd`` is a bit wider than the register: a step adds ``P`` clocks, which may go
#: past a time-out near ``2**WD_W``.
LIVE = data.StructLayout({
    "fa": 1, "fa_cnt": FILT_W, "fb": 1, "fb_cnt": FILT_W, "fi": 1, "fi_cnt": FILT_W,
    "ca": 1, "cb": 1, "ci": 1, "na": 1, "nb": 1, "ni": 1,
    "pos": POS_W, "dir": 1, "dir_known": 1, "idx_seen": 1,
    "upc": UPC_W, "pre": PRE_W, "timer": CAP_W, "cdir": 1,
    "acc": UT_W, "ut_cnt": UT_W, "ut_delta": UT_W,
    "cap_period": CAP_W, "cap_povf": 1, "cap_pdchg": 1,
    "wd": WD_W + 1, "stall": 1, "perr": PERR_W,
})

#: the live fields no read returns and no filter uses: in block RAM, not in the ring
#: (written at the step, fetched a cycle before the channel's next)
SLOW_FIELDS = ("acc", "ut_cnt", "wd", "upc", "pre", "cdir", "dir_known")
RING = data.StructLayout({k: v.shape for k, v in LIVE if k not in SLOW_FIELDS})
SLOW = data.StructLayout({k: v.shape for k, v in LIVE if k in SLOW_FIELDS})

#: bus-readable configuration registers (a word each in the bus copy)
CONFIG = ("ctrl", "max", "ut_period", "wd_timeout")
#: the datapath's configuration word: register -> bits stored (byte lanes)
DP_WORD = {"ctrl": _width(CH["ctrl"]), "max": CH["max"]["value"].width, "ut_period": UT_W,
           "wd_timeout": WD_W}


def _mask(name):
    """The bits a write to channel register ``name`` stores."""
    return sum(((1 << f.width) - 1) << f.shift for f in CH[name].fields)


class QEPTDM(Peripheral):
    """The N-channel QEP block, one datapath time-multiplexed (module docs).
    Its bus agent is its own (no :class:`hdl.regs.RegisterBank`)."""

    uses_bank = False

    def __init__(self, *, name="qep", tdm=True, **params):
        if tdm is not True:
            raise ValueError(f"QEPTDM is the time-multiplexed block (tdm=True), not tdm={tdm!r}: "
                             f"hdl.qep.QEP is the other")
        super().__init__(spec.describe(tdm=True, **params), name=name)
        self.channels = self.core.params["channels"]

    def elaborate(self, platform):
        m = Module()
        N = self.channels
        P = max(N, 2)
        bus = self.bus
        chb = (CH_STRIDE - 1).bit_length()

        #: (name, memory) of every memory, for the tests' collision check
        self.memories = []

        def mem(name, width, depth):
            mm = Memory(shape=width, depth=depth, init=[],
                        attrs={"ram_style": "block", "no_rw_check": 1})
            m.submodules[name] = mm
            self.memories.append((name, mm))
            return mm

        # -- phase: channel ph is stepped this cycle (ph >= N: no channel)
        ph = Signal(range(P), name="ph")
        onehot = Signal(P, init=1, name="ph_onehot")
        m.d.sync += [ph.eq(Mux(ph == P - 1, 0, ph + 1)),
                     onehot.eq(Cat(onehot[P - 1], onehot[:P - 1]))]

        def mod_p(v):                         # v in 0 .. 2P - 1
            return Mux(v >= P, v - P, v)
        # channel addresses of the memories: the head, the next cycle's, the one after
        # (one channel: always 0)
        ph0 = Signal(range(N), name="ph0")
        ph1 = Signal(range(N), name="ph1")
        ph2 = Signal(range(N), name="ph2")
        if N > 1:
            m.d.comb += [ph0.eq(ph), ph1.eq(mod_p(ph + 1)), ph2.eq(mod_p(ph + 2))]

        # -- reset: clear the memories (a word per cycle, reads off), then refill
        #    the two fetches; the ring holds its reset state meanwhile
        n_cfg = len(CONFIG) * N               # the bus copy's words, the deepest memory
        refill = 2
        clearing = Signal(init=1, name="clearing")
        wiping = Signal(name="wiping")
        clr_at = Signal(range(n_cfg + refill), name="clear_at")
        m.d.comb += wiping.eq(clearing & (clr_at < n_cfg))
        with m.If(clearing):
            m.d.sync += clr_at.eq(clr_at + 1)
            with m.If(clr_at == n_cfg + refill - 1):
                m.d.sync += clearing.eq(0)

        # -- synchronizers at the full clock
        s1 = {p: Signal(N, name=f"{p}_s1") for p in ("a", "b", "index")}
        s2 = {p: Signal(N, name=f"{p}_s2") for p in ("a", "b", "index")}
        for p in s1:
            m.d.sync += [s1[p].eq(getattr(self.pins, p)), s2[p].eq(s1[p])]

        # -- bus decode
        ack = Signal(name="ack")
        in_ch = Signal(name="in_ch")
        bch = Signal(range(P), name="bus_ch")
        boff = Signal(chb, name="bus_off")
        m.d.comb += [in_ch.eq((bus.address >= CH_BASE) &
                              (bus.address < CH_BASE + N * CH_STRIDE)),
                     bch.eq((bus.address - CH_BASE)[chb:]), boff.eq(bus.address[:chb])]
        hit = {name: Signal(name=f"hit_{name}") for name in CH_REGS}
        for name, off in CH_REGS.items():
            m.d.comb += hit[name].eq(in_ch & (boff == off))
        ghit = {name: Signal(name=f"ghit_{name}") for name in GLOBAL_REGS}
        for name, off in GLOBAL_REGS.items():
            m.d.comb += ghit[name].eq(bus.address == off)
        hit_any = Cat(*hit.values(), *ghit.values()).any()
        chsel = Signal(N, name="bus_ch_onehot")
        m.d.comb += chsel.eq(Cat(bch == k for k in range(N)))
        start = (bus.read | bus.write) & ~ack & ~clearing
        # a channel read waits for the cycle its channel is next (ring[1]; one
        # channel: the idle phase): no slot multiplexer, no latch being written
        nxt_ch = Signal(range(P), name="next_ch")
        m.d.comb += nxt_ch.eq(Mux(ph == P - 1, 0, ph + 1))
        # and a snapshot register's read while its channel's snapshot is pending
        rwait = Signal(name="read_wait")
        snap_wait = Signal(name="snap_wait")
        m.d.comb += rwait.eq(bus.read & in_ch & ((bch != nxt_ch) | snap_wait))
        hold = Signal(name="load_hold")       # a load waits for the channel's step cycle
        m.d.comb += hold.eq(bus.write & hit["load"] & (bch != ph))
        sample = Signal(name="sample")        # the cycle a transfer acts in
        m.d.comb += sample.eq(start & ~rwait & ~hold)
        m.d.sync += [ack.eq(sample),
                     bus.writeresponsevalid.eq(ack & bus.write)]
        wr = sample & bus.write
        rd = sample & bus.read
        at_head = Signal(name="at_head")      # a channel is stepped now
        m.d.comb += at_head.eq((onehot[:N]).any() & ~clearing)

        # -- the datapath's configuration, fetched a cycle ahead. A write to the
        #    channel fetched this cycle is committed in the transfer's second cycle
        #    (when N >= 2; with N = 1 the fetch skips the cycle of the write instead)
        lanes = []          # (register, byte lane in the register, bit offset in the word)
        at = 0
        filt_f = CH["ctrl"]["filt"]
        filt_lanes = range(filt_f.shift // LANE, -(-(filt_f.shift + filt_f.width) // LANE))
        for name, bits in DP_WORD.items():
            for lane in range(-(-bits // LANE)):
                if name == "ctrl" and lane in filt_lanes:
                    continue                  # the filters' length: cfg_filt
                lanes.append((name, lane, at))
                at += LANE
        dp = mem("cfg_dp", at, N)
        dpw = dp.write_port(granularity=LANE)
        dpr = dp.read_port()
        defer = Signal(name="cfg_defer")
        m.d.sync += defer.eq(wr & in_ch & (bch == ph1) & (N > 1))
        commit = Signal(name="cfg_commit")    # the bus signals of this cycle go in
        m.d.comb += commit.eq((wr & ~((bch == ph1) & (N > 1))) | (ack & defer))
        dp_en = []
        for name, lane, off in lanes:
            dp_en.append(wiping | (commit & hit[name] & bus.byteenable[lane]))
        masked = {name: bus.writedata & _mask(name) for name in DP_WORD}
        m.d.comb += [
            dpw.addr.eq(Mux(wiping, clr_at, bch)), dpw.en.eq(Cat(*dp_en)),
            dpw.data.eq(Mux(wiping, 0, Cat(masked[name][LANE * lane:LANE * (lane + 1)]
                                             for name, lane, off in lanes))),
            dpr.addr.eq(ph1), dpr.en.eq(~wiping & ~((N == 1) & wr)),
        ]
        cfg = {}
        for name, bits in DP_WORD.items():
            have = {lane: off for n, lane, off in lanes if n == name}
            cfg[name] = Cat(dpr.data[have[lane]:have[lane] + LANE] if lane in have
                            else Const(0, LANE) for lane in range(-(-bits // LANE)))[:bits]
        # the filters decide a cycle ahead: their length, fetched two cycles ahead
        fl = mem("cfg_filt", FILT_W, N)
        flw = fl.write_port()
        flr = fl.read_port()
        wfilt = bus.writedata[filt_f.shift:filt_f.shift + FILT_W]
        defer2 = Signal(name="filt_defer")
        m.d.sync += defer2.eq(wr & hit["ctrl"] & (bch == ph2) & (N > 1))
        m.d.comb += [
            flw.addr.eq(Mux(wiping, clr_at, bch)),
            flw.data.eq(Mux(wiping, 0, Mux(wfilt == 0, 0, wfilt - 1))),
            flw.en.eq(wiping | (hit["ctrl"] & bus.byteenable[filt_f.shift // LANE] &
                                  ((wr & ~((bch == ph2) & (N > 1))) | (ack & defer2)))),
            flr.addr.eq(ph2), flr.en.eq(~wiping & ~((N == 1) & wr)),
        ]
        n_less = flr.data                     # max(filt - 1, 0) of the channel at ring[1]

        # -- the bus's copy of the configuration: word ch * len(CONFIG) + register
        cb = mem("cfg_bus", DATA_WIDTH, n_cfg)
        cbw = cb.write_port(granularity=LANE)
        cbr = cb.read_port()
        cfg_idx = Signal(range(len(CONFIG)), name="cfg_idx")
        m.d.comb += cfg_idx.eq(0)
        for i, name in enumerate(CONFIG):
            with m.If(hit[name]):
                m.d.comb += cfg_idx.eq(i)
        cfg_mask = Signal(DATA_WIDTH, name="cfg_mask")
        m.d.comb += cfg_mask.eq(0)
        for name in CONFIG:
            with m.If(hit[name]):
                m.d.comb += cfg_mask.eq(_mask(name))
        is_cfg = Cat(hit[n] for n in CONFIG).any()
        m.d.comb += [
            cbw.addr.eq(Mux(wiping, clr_at, Cat(cfg_idx, bch))),
            cbw.data.eq(Mux(wiping, 0, bus.writedata & cfg_mask)),
            cbw.en.eq(Mux(wiping, (1 << len(bus.byteenable)) - 1,
                          Mux(wr & is_cfg, bus.byteenable, 0))),
            cbr.addr.eq(Cat(cfg_idx, bch)), cbr.en.eq(rd & is_cfg),
        ]

        # -- pending commands per channel, taken at the channel's step
        rearm_p = Signal(N, name="rearm_pend")
        clrp_p = Signal(N, name="clr_perr_pend")
        snap_p = Signal(N, name="snap_pend")
        cmd = CH["cmd"]
        latch_f = next(r for r in self.core.registers if r.name == "snapshot")["latch"]
        latch_bit = bus.writedata[latch_f.shift] & bus.byteenable[latch_f.shift // LANE]

        def cmd_bit(f):
            return bus.writedata[cmd[f].shift] & bus.byteenable[cmd[f].shift // LANE]
        # a command written in cycle c becomes pending at edge c + 1, so that it
        # is taken at the channel's first step in a cycle >= c + 2, as a
        # configuration write (the step of cycle c + 1 does not see it)
        for vec, setb in ((rearm_p, Mux(wr & hit["cmd"] & cmd_bit("rearm"), chsel, 0)),
                          (clrp_p, Mux(wr & hit["cmd"] & cmd_bit("clr_perr"), chsel, 0)),
                          (snap_p, Mux(wr & ghit["snapshot"] & latch_bit, (1 << N) - 1, 0))):
            new_bits = Signal(N, name=f"{vec.name}_new")
            m.d.sync += [new_bits.eq(setb), vec.eq((vec & ~onehot[:N]) | new_bits)]

        m.d.comb += snap_wait.eq((hit["snap_pos"] | hit["snap_delta"] | hit["snap_cap"]) &
                                 (snap_p & chsel).any())

        def taken(vec):
            return (vec & onehot[:N]).any()
        do_rearm, do_clrp, do_snap = (taken(v) for v in (rearm_p, clrp_p, snap_p))
        # sampled in the channel's step cycle; a load takes the whole word (a
        # write with fewer byte lanes loads nothing)
        do_load = wr & hit["load"] & bus.byteenable.all()

        # -- the ring: ring[0] is the head; ring[1] the next (its filters decide now)
        ring = [Signal(RING, name=f"ring{j}") for j in range(N)]
        st = Signal(LIVE, name="head_state")  # the head: its ring slot and its slow fields
        new = Signal(LIVE, name="stepped")
        nxt = ring[1] if N > 1 else ring[0]   # the channel whose filters decide now
        filtered = Signal(RING, name="filtered")   # nxt with its filters' decision
        sl = mem("slow", SLOW.size, N)
        slw = sl.write_port()
        slr = sl.read_port()
        slow_rd = SLOW(slr.data)
        slow_wr = Signal(SLOW, name="slow_next")
        for name, _ in RING:
            m.d.comb += st[name].eq(ring[0][name])
        for name, _ in SLOW:
            m.d.comb += [st[name].eq(slow_rd[name]), slow_wr[name].eq(new[name])]
        m.d.comb += [slw.addr.eq(Mux(wiping, clr_at, ph0)),
                     slw.data.eq(Mux(wiping, 0, slow_wr.as_value())),
                     slw.en.eq(wiping | at_head),
                     # fetched for the next cycle's head (one channel: when not written)
                     slr.addr.eq(ph1), slr.en.eq(~wiping & (~at_head if N == 1 else 1))]
        # the pins of the channel at ring[1] (N = 1: the one channel, in the idle phase)
        nxt_hot = Cat(onehot[P - 1], onehot[:P - 1])[:N] if N > 1 else Const(1, 1)
        sample_pins = {p: (s2[p] & nxt_hot).any() for p in s2}

        def filt_stage(out, cnt, s, tag):
            accept = (s != out) & (cnt >= n_less)
            m.d.comb += [
                getattr(filtered, f"c{tag}").eq(accept),
                getattr(filtered, f"n{tag}").eq(Mux(accept, s, out)),
                getattr(filtered, f"f{tag}_cnt").eq(Mux((s == out) | accept, 0, cnt + 1)),
            ]
        m.d.comb += filtered.eq(nxt)
        filt_stage(nxt.fa, nxt.fa_cnt, sample_pins["a"], "a")
        filt_stage(nxt.fb, nxt.fb_cnt, sample_pins["b"], "b")
        filt_stage(nxt.fi, nxt.fi_cnt, sample_pins["index"], "i")
        with m.If(~clearing):
            if N > 1:
                for j in range(1, N - 1):
                    m.d.sync += ring[j].eq(ring[j + 1])
                m.d.sync += [ring[0].eq(filtered)]
                for name, _ in RING:
                    m.d.sync += ring[N - 1][name].eq(new[name])
            else:
                with m.If(at_head):
                    for name, _ in RING:
                        m.d.sync += ring[0][name].eq(new[name])
                with m.Else():
                    m.d.sync += ring[0].eq(filtered)

        # -- one step of the head channel (hdl.qep.QEPChannel's logic, timers by P)
        ctrl = cfg["ctrl"]

        def cf(name):
            f = CH["ctrl"][name]
            return ctrl[f.shift:f.shift + f.width]
        ev = {name: Signal(name=f"ev_{name}") for name in FLAGS}
        ca, cb_, ci = st.ca, st.cb, st.ci
        na, nb, ni = st.na, st.nb, st.ni
        fa, fb, fi = st.fa, st.fb, st.fi
        count, up = decode(m, cf("mode"), cf("inv"), ca, cb_, na, nb, fa, fb, ev["perr"])
        inc, counted = count_position(m, st.pos, cfg["max"], cf("max_en"), count, up,
                                      ev["ovf"], ev["unf"])
        on = CH["ctrl"]["idx_rst"].enum
        idx_rst = cf("idx_rst")
        idx_event = Signal(name="idx_event")
        m.d.comb += idx_event.eq(ci & Mux(cf("idx_edge"), fi & ~ni, ni & ~fi))
        seen = st.idx_seen & ~do_rearm
        idx_reset = idx_event & ((idx_rst == on["every"]) | ((idx_rst == on["first"]) & ~seen))
        m.d.comb += [ev["idx"].eq(idx_event), ev["fidx"].eq(idx_event & ~seen)]
        # unit timer: P clocks a step, the remainder kept
        utp = cfg["ut_period"]
        acc_inc = (st.acc + inc)[:UT_W]
        ut_sum = Signal(UT_W + 1, name="ut_sum")
        ut_to = Signal(name="ut_to")
        m.d.comb += [ut_sum.eq(st.ut_cnt + P), ut_to.eq((utp != 0) & (ut_sum >= utp)),
                     ev["ut"].eq(ut_to)]
        # the clocks of the step past the period; none when the period is shorter
        # than a step, or when the count was past it (the period was lowered)
        ut_over = Signal(UT_W + 1, name="ut_over")
        m.d.comb += ut_over.eq(ut_sum - utp)
        ut_rem = Mux((utp < P) | (ut_over >= P), 0, ut_over[:UT_W])
        # capture unit: the prescaler counts steps
        cap_max = (1 << CAP_W) - 1
        pmask = Signal(PRE_W, name="pmask")
        m.d.comb += pmask.eq((Const(1, PRE_W + 1) << cf("ccps")) - 1)
        tick = (st.pre & pmask) == pmask
        dchg_now = count & st.dir_known & (up != st.dir)
        upps = cf("upps")
        uev = Signal(name="uev")
        m.d.comb += [uev.eq(count & (st.upc + 1 >= (Const(1, 1 << len(upps)) << upps))),
                     ev["cap"].eq(uev), ev["cap_dir"].eq(uev & (st.cdir | dchg_now)),
                     ev["cap_ovf"].eq(~uev & tick & (st.timer == cap_max - 1))]
        # watchdog: P clocks a step
        wdt = cfg["wd_timeout"]
        edge = ca | cb_
        wd_run = (wdt != 0) & (st.wd < wdt)
        wd_sum = Signal(WD_W + 1, name="wd_sum")
        m.d.comb += [wd_sum.eq(st.wd + P), ev["wd"].eq(~edge & wd_run & (wd_sum >= wdt))]
        perr_max = (1 << PERR_W) - 1
        pc = Mux(do_clrp, 0, st.perr)
        m.d.comb += [
            new.eq(st),
            new.pos.eq(Mux(do_load, bus.writedata, Mux(idx_reset, 0, counted))),
            new.dir.eq(Mux(count, up, st.dir)), new.dir_known.eq(st.dir_known | count),
            new.idx_seen.eq(seen | idx_event),
            new.upc.eq(Mux(count, Mux(uev, 0, st.upc + 1), st.upc)),
            new.pre.eq(Mux(uev, 1, st.pre + 1)),
            new.timer.eq(Mux(uev, pmask == 0,
                             Mux(tick & (st.timer != cap_max), st.timer + 1, st.timer))),
            new.cdir.eq(Mux(uev, 0, st.cdir | dchg_now)),
            new.cap_period.eq(Mux(uev, st.timer, st.cap_period)),
            new.cap_povf.eq(Mux(uev, st.timer == cap_max, st.cap_povf)),
            new.cap_pdchg.eq(Mux(uev, st.cdir | dchg_now, st.cap_pdchg)),
            new.acc.eq(Mux(ut_to, 0, acc_inc)),
            new.ut_cnt.eq(Mux(utp == 0, 0, Mux(ut_to, ut_rem, ut_sum))),
            new.ut_delta.eq(Mux(ut_to, acc_inc, st.ut_delta)),
            new.wd.eq(Mux(edge, 0, Mux(wd_run, wd_sum, st.wd))),
            new.stall.eq(~edge & (wdt != 0) & (~wd_run | (wd_sum >= wdt))),
            new.perr.eq(Mux(ev["perr"] & (pc != perr_max), pc + 1, pc)),
            new.fa.eq(na), new.fb.eq(nb), new.fi.eq(ni),
        ]

        # -- latched registers, written at the head's step
        lat_val = {"idx_pos": counted, "ut_pos": counted,
                   "snap": Cat(st.pos, st.ut_delta,
                               _pack(CH["snap_cap"], period=st.cap_period, timer=st.timer))}
        lat_en = {"idx_pos": idx_event, "ut_pos": ut_to, "snap": do_snap}
        lat_rd = {}
        lat_valid = {}
        head_ch = onehot[:N]
        for name, value in lat_val.items():
            lm = mem(f"lat_{name}", len(value), N)
            lw = lm.write_port()
            lr = lm.read_port()
            # not cleared: a channel's entry reads 0 until first written (lat_valid)
            valid = Signal(N, name=f"{name}_valid")
            lat_valid[name] = valid
            m.d.sync += valid.eq(valid | Mux(lat_en[name] & at_head, head_ch, 0))
            m.d.comb += [lw.addr.eq(ph0), lw.data.eq(value),
                         lw.en.eq(lat_en[name] & at_head),
                         lr.addr.eq(bch), lr.en.eq(rd & in_ch)]
            lat_rd[name] = lr.data
        snap_words = {"snap_pos": lat_rd["snap"][:POS_W],
                      "snap_delta": lat_rd["snap"][POS_W:POS_W + UT_W],
                      "snap_cap": lat_rd["snap"][POS_W + UT_W:]}

        # -- flags, irq_en (flip-flops per channel, the event manager's semantics)
        nf = len(FLAGS)
        evv = Cat(ev[name] for name in FLAGS)
        flags = [Signal(nf, name=f"ch{k}_flags") for k in range(N)]
        irq_en = [Signal(nf, name=f"ch{k}_irq_en") for k in range(N)]
        wbits = bus.writedata[:nf] & Cat(b.replicate(LANE) for b in bus.byteenable)[:nf]
        pending = []
        for k in range(N):
            wk = wr & chsel[k]
            m.d.sync += flags[k].eq((flags[k] & ~Mux(wk & hit["flags"], wbits, 0)) |
                                    Mux(onehot[k] & ~clearing, evv, 0) |
                                    Mux(wk & hit["irq_force"], wbits, 0))
            with m.If(wk & hit["irq_en"]):
                for b in range(-(-nf // LANE)):
                    lo, hi = LANE * b, min(nf, LANE * (b + 1))
                    with m.If(bus.byteenable[b]):
                        m.d.sync += irq_en[k][lo:hi].eq(bus.writedata[lo:hi])
            pending.append((flags[k] & irq_en[k]).any())
        m.d.comb += self.irq.eq(Cat(*pending).any())

        # -- read path: the live values of the addressed channel (ring[1], where
        #    a read waits for it) registered in the sampling cycle; memories read
        #    out in the next
        live = nxt
        fl_k = Signal(nf, name="rd_flags")
        en_k = Signal(nf, name="rd_irq_en")
        for k in range(N):
            with m.If(chsel[k]):
                m.d.comb += [fl_k.eq(flags[k]), en_k.eq(irq_en[k])]
        info = next(r for r in self.core.registers if r.name == "info")
        parts = [
            (hit["pos"], live.pos),
            (hit["status"], _pack(CH["status"], a=live.fa, b=live.fb, index=live.fi,
                                  dir=live.dir, idx_seen=live.idx_seen, stall=live.stall)),
            (hit["perr_count"], live.perr), (hit["ut_delta"], live.ut_delta),
            (hit["cap_period"], _pack(CH["cap_period"], period=live.cap_period,
                                      ovf=live.cap_povf, dchg=live.cap_pdchg)),
            (hit["flags"], fl_k), (hit["irq_en"], en_k),
            (ghit["info"], _pack(info, **{f.name: Const(f.reset, f.width)
                                          for f in info.fields})),
            (ghit["irq_pending"], Cat(*pending)),
        ]
        word = Const(0, DATA_WIDTH)
        for h, v in parts:
            word = word | Mux(h, v, 0)
        rdq = Signal(DATA_WIDTH, name="rd_q")
        err = Signal(name="err")
        from_mem = {name: Signal(name=f"rsel_{name}")
                    for name in ("cfg", "idx_pos", "ut_pos", *snap_words)}
        # readdata holds a read's value until the next read (docs/avalon.md)
        with m.If(sample):
            m.d.sync += err.eq(~hit_any)
            with m.If(bus.read):
                m.d.sync += [rdq.eq(word), from_mem["cfg"].eq(is_cfg),
                             *(from_mem[n].eq(hit[n] & (lat_valid[n] & chsel).any())
                               for n in ("idx_pos", "ut_pos"))]
                for name in snap_words:
                    m.d.sync += from_mem[name].eq(hit[name] &
                                                  (lat_valid["snap"] & chsel).any())
        out = rdq | Mux(from_mem["cfg"], cbr.data, 0)
        out = out | Mux(from_mem["idx_pos"], lat_rd["idx_pos"], 0)
        out = out | Mux(from_mem["ut_pos"], lat_rd["ut_pos"], 0)
        for name, v in snap_words.items():
            out = out | Mux(from_mem[name], v, 0)
        m.d.comb += [bus.readdata.eq(out),
                     bus.waitrequest.eq(start | clearing),
                     bus.response.eq(Mux(err, avalon.Response.SLVERR, avalon.Response.OKAY))]
        return m
