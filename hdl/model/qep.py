"""Golden model of the QEP decoder block (:mod:`hdl.qep`), exact to the cycle.

Pure Python (no Amaranth). This module is also the one source of the QEP
register *layout* (word offsets, channel stride, bit positions): the RTL in
:mod:`hdl.qep` imports these constants and adds the descriptions, so the
model and the hardware cannot disagree on where a bit lives.

Cycle semantics (identical to the RTL)
--------------------------------------
* :meth:`QEPModel.read` returns what a bus read whose first cycle is the
  current cycle returns: the state after the edges so far. Reads have no side
  effects.
* :meth:`QEPModel.write` is applied at the next clock edge, together with
  the hardware update of that edge: command fields (``load``, ``cmd``,
  ``snapshot``, ``irq_force``) act at that edge; a new RW configuration value
  is used by the logic from the following cycle; a RW1C clear and a hardware
  set of the same flag at the same edge leave the flag set.
* :meth:`QEPModel.tick` advances clock edges with the current pins. With the
  pins constant it steps cycle by cycle only until the synchronizers and
  filters have settled, then jumps arithmetically (unit timer, capture
  prescaler and timer, watchdog), identically to stepping one by one.
"""

from __future__ import annotations

from . import lanes as _lanes

import copy

__all__ = ["QEPModel", "QEPChannelModel", "GLOBAL_REGS", "CH_REGS", "CH_BASE", "CH_STRIDE",
           "FLAGS", "CTRL", "STATUS", "CMD", "CAP_PERIOD", "SNAP_CAP", "INFO",
           "MODE_X4", "MODE_X2", "MODE_X1", "MODE_DIR", "MAX_CHANNELS", "reg_offset"]

MASK32 = 0xFFFF_FFFF

#: Maximum number of channels of one QEP block.
MAX_CHANNELS = 8

# -- register layout (word offsets) -----------------------------------------
#: Global registers of the block, word offsets.
GLOBAL_REGS = {"info": 0, "snapshot": 1, "irq_pending": 2}
#: Word offset of channel 0's register group, and the stride between groups.
CH_BASE = 0x20
CH_STRIDE = 0x20
#: Per-channel registers, word offsets inside the channel's group.
CH_REGS = {
    "ctrl": 0, "pos": 1, "load": 2, "max": 3, "idx_pos": 4, "status": 5,
    "flags": 6, "irq_en": 7, "irq_force": 8, "cmd": 9, "perr_count": 10,
    "ut_period": 11, "ut_pos": 12, "ut_delta": 13, "cap_period": 14,
    "wd_timeout": 15, "snap_pos": 16, "snap_delta": 17, "snap_cap": 18,
}
#: Interrupt sources, bit i of ``flags`` / ``irq_en`` / ``irq_force``.
FLAGS = ("ovf", "unf", "idx", "fidx", "perr", "ut", "cap", "cap_ovf", "cap_dir", "wd")
#: (shift, width) of the fields of each register.
CTRL = {"mode": (0, 2), "inv": (2, 1), "idx_edge": (3, 1), "idx_rst": (4, 2),
        "max_en": (6, 1), "filt": (8, 8), "ccps": (16, 3), "upps": (20, 4)}
STATUS = {"a": (0, 1), "b": (1, 1), "index": (2, 1), "dir": (3, 1), "idx_seen": (4, 1),
          "stall": (5, 1)}
CMD = {"rearm": (0, 1), "clr_perr": (1, 1)}
CAP_PERIOD = {"period": (0, 16), "ovf": (16, 1), "dchg": (17, 1)}
SNAP_CAP = {"period": (0, 16), "timer": (16, 16)}
INFO = {"channels": (0, 4), "stride": (8, 8), "ch_base": (16, 8)}
#: Widths of the non-32-bit values.
FILT_W, PERR_W, WD_W, CAP_W, PRE_W, UPC_W = 8, 16, 24, 16, 7, 12

MODE_X4, MODE_X2, MODE_X1, MODE_DIR = 0, 1, 2, 3

CAP_MAX = (1 << CAP_W) - 1
PERR_MAX = (1 << PERR_W) - 1
NFLAGS = len(FLAGS)
FLAG_MASK = (1 << NFLAGS) - 1
_BIT = {name: 1 << i for i, name in enumerate(FLAGS)}
# The same bits and fields as plain module constants, for the per-cycle code.
(_OVF, _UNF, _IDX, _FIDX, _PERR, _UT, _CAP, _CAP_OVF, _CAP_DIR, _WD) = (1 << i for i in
                                                                      range(NFLAGS))
_FILT_MASK = (1 << FILT_W) - 1
_PRE_MASK = (1 << PRE_W) - 1
_UPC_MASK = (1 << UPC_W) - 1


# The per-cycle code reads the CTRL fields with these shifts and masks inlined.
assert CTRL == {"mode": (0, 2), "inv": (2, 1), "idx_edge": (3, 1), "idx_rst": (4, 2),
                "max_en": (6, 1), "filt": (8, 8), "ccps": (16, 3), "upps": (20, 4)}
assert FILT_W == 8 and MODE_DIR == 3


def reg_offset(name, channel=None):
    """Word offset of a global register (``channel=None``) or of a channel's."""
    if channel is None:
        return GLOBAL_REGS[name]
    return CH_BASE + CH_STRIDE * channel + CH_REGS[name]


def _get(value, spec):
    shift, width = spec
    return (value >> shift) & ((1 << width) - 1)




def _fmask(spec):
    shift, width = spec
    return ((1 << width) - 1) << shift


class _Filter:
    """Two-flop synchronizer and digital glitch filter of one input."""
    __slots__ = ("s1", "s2", "out", "cnt")

    def __init__(self):
        self.s1 = self.s2 = self.out = self.cnt = 0

    def next_out(self, n):
        if self.s2 != self.out and self.cnt + 1 >= n:
            return self.s2
        return self.out

    def commit(self, pin, n, nxt):
        if self.s2 == self.out or nxt != self.out:
            self.cnt = 0
        else:
            self.cnt = (self.cnt + 1) & ((1 << FILT_W) - 1)
        self.out = nxt
        self.s2 = self.s1
        self.s1 = pin

    def settled(self, pin):
        return self.s1 == pin and self.s2 == pin and self.out == pin and self.cnt == 0


class QEPChannelModel:
    """State of one QEP channel and its next-state function.

    All attributes are register-visible state or internal state of the RTL
    channel (:class:`hdl.qep.QEPChannel`), under the same names.
    """

    def __init__(self):
        # configuration (RW registers)
        self.ctrl = 0
        self.max = 0
        self.ut_period = 0
        self.wd_timeout = 0
        self.irq_en = 0
        self.flags = 0
        # inputs
        self.fa, self.fb, self.fi = _Filter(), _Filter(), _Filter()
        # counter state
        self.pos = 0
        self.dir = 0
        self.idx_pos = 0
        self.idx_seen = 0
        self.perr_count = 0
        self.ut_cnt = 0
        self.acc = 0
        self.ut_pos = 0
        self.ut_delta = 0
        self.pre = 0
        self.timer = 0
        self.upc = 0
        self.cdir = 0
        self.cap_period = 0
        self.cap_povf = 0
        self.cap_pdchg = 0
        self.wd = 0
        self.snap_pos = 0
        self.snap_delta = 0
        self.snap_cap = 0

    # -- register values --------------------------------------------------
    def status(self):
        t = self.wd_timeout
        stall = int(t != 0 and self.wd >= t)
        return (self.fa.out | self.fb.out << 1 | self.fi.out << 2 | self.dir << 3 |
                self.idx_seen << 4 | stall << 5)

    def cap_period_reg(self):
        return self.cap_period | self.cap_povf << 16 | self.cap_pdchg << 17

    @property
    def pending(self):
        return bool(self.flags & self.irq_en)

    # -- one clock edge ---------------------------------------------------
    def step(self, a, b, i, *, load=None, snap=False, rearm=False, clr_perr=False):
        """Advance one edge with pins ``a``, ``b``, ``i`` and the commands of
        a bus write at this edge; return the event bits set at this edge."""
        c = self.ctrl
        mode = c & 3                    # CTRL fields, see the _CTRL_LAYOUT check
        inv = (c >> 2) & 1
        n = (c >> 8) & 0xFF
        # filters: next outputs (_Filter.next_out), inlined
        qa, qb, qi = self.fa, self.fb, self.fi
        fa, fb, fi = qa.out, qb.out, qi.out
        na = qa.s2 if (qa.s2 != fa and qa.cnt + 1 >= n) else fa
        nb = qb.s2 if (qb.s2 != fb and qb.cnt + 1 >= n) else fb
        ni = qi.s2 if (qi.s2 != fi and qi.cnt + 1 >= n) else fi
        ca, cb = na != fa, nb != fb
        ev = 0
        # -- decode
        count = False
        up = 0
        if mode == MODE_DIR:
            if ca and na:
                count, up = True, nb ^ inv
        else:
            if ca and cb:
                ev |= _PERR
            elif ca or cb:
                up = (int(na != fb) if ca else int(nb == fa)) ^ inv
                if mode == MODE_X4:
                    count = True
                elif mode == MODE_X2:
                    count = ca
                else:
                    count = ca and fb == 0
        # -- position counter with wrap
        pos = self.pos
        counted = pos
        if count:
            max_en = (c >> 6) & 1
            if up:
                if max_en:
                    if pos >= self.max:
                        counted = 0
                        ev |= _OVF
                    else:
                        counted = pos + 1
                else:
                    counted = (pos + 1) & MASK32
                    if pos == 0x7FFF_FFFF:
                        ev |= _OVF
            else:
                if max_en:
                    if pos == 0:
                        counted = self.max
                        ev |= _UNF
                    else:
                        counted = pos - 1
                else:
                    counted = (pos - 1) & MASK32
                    if pos == 0x8000_0000:
                        ev |= _UNF
            inc = 1 if up else -1
        else:
            inc = 0
        # -- index
        idx_event = (fi and not ni) if (c >> 3) & 1 else (ni and not fi)
        idx_reset = False
        if idx_event:
            idx_rst = (c >> 4) & 3
            ev |= _IDX
            if not self.idx_seen:
                ev |= _FIDX
            idx_reset = idx_rst == 1 or (idx_rst == 2 and not self.idx_seen)
        # -- snapshot (the values a read in this cycle returns)
        if snap:
            self.snap_pos = self.pos
            self.snap_delta = self.ut_delta
            self.snap_cap = self.cap_period | self.timer << 16
        # -- unit timer
        p = self.ut_period
        acc_inc = (self.acc + inc) & MASK32
        if p == 0:
            self.ut_cnt = 0
            self.acc = acc_inc
        elif self.ut_cnt + 1 >= p:
            ev |= _UT
            self.ut_cnt = 0
            self.ut_pos = counted
            self.ut_delta = acc_inc
            self.acc = 0
        else:
            self.ut_cnt += 1
            self.acc = acc_inc
        # -- capture unit
        dchg_now = count and up != self.dir
        uev = False
        if count:
            if self.upc + 1 >= 1 << ((c >> 20) & 15):
                uev = True
                self.upc = 0
            else:
                self.upc = (self.upc + 1) & _UPC_MASK
        mask = (1 << ((c >> 16) & 7)) - 1
        if uev:
            ev |= _CAP
            d = self.cdir or dchg_now
            if d:
                ev |= _CAP_DIR
            self.cap_period = self.timer
            self.cap_povf = int(self.timer == CAP_MAX)
            self.cap_pdchg = int(d)
            self.cdir = 0
            self.timer = int(mask == 0)     # the event's own cycle starts the new period
            self.pre = 1
        else:
            if dchg_now:
                self.cdir = 1
            if (self.pre & mask) == mask and self.timer != CAP_MAX:
                self.timer += 1
                if self.timer == CAP_MAX:
                    ev |= _CAP_OVF
            self.pre = (self.pre + 1) & _PRE_MASK
        if count:
            self.dir = up
        # -- watchdog
        t = self.wd_timeout
        if ca or cb:
            self.wd = 0
        elif t != 0 and self.wd < t:
            self.wd += 1
            if self.wd == t:
                ev |= _WD
        # -- phase-error counter
        pc = 0 if clr_perr else self.perr_count
        if ev & _PERR and pc != PERR_MAX:
            pc += 1
        self.perr_count = pc
        # -- position, index latch
        if idx_event:
            self.idx_pos = counted
        if load is not None:
            self.pos = load
        elif idx_reset:
            self.pos = 0
        else:
            self.pos = counted
        self.idx_seen = int(not rearm and (self.idx_seen or idx_event))
        # -- filters and synchronizers (_Filter.commit), inlined
        qa.cnt = 0 if (qa.s2 == fa or na != fa) else (qa.cnt + 1) & _FILT_MASK
        qa.out, qa.s2, qa.s1 = na, qa.s1, a
        qb.cnt = 0 if (qb.s2 == fb or nb != fb) else (qb.cnt + 1) & _FILT_MASK
        qb.out, qb.s2, qb.s1 = nb, qb.s1, b
        qi.cnt = 0 if (qi.s2 == fi or ni != fi) else (qi.cnt + 1) & _FILT_MASK
        qi.out, qi.s2, qi.s1 = ni, qi.s1, i
        return ev

    # -- fast path -----------------------------------------------------------
    def settled(self, a, b, i):
        """True when, with these pins held, no input edge can occur any more."""
        return self.fa.settled(a) and self.fb.settled(b) and self.fi.settled(i)

    def jump(self, n):
        """Advance ``n`` edges with settled inputs and no bus commands;
        return the event bits set during them."""
        ev = 0
        # unit timer
        p = self.ut_period
        if p == 0:
            self.ut_cnt = 0
        else:
            e1 = max(p - 1 - self.ut_cnt, 0) + 1
            if n >= e1:
                ev |= _UT
                self.ut_pos = self.pos
                self.ut_delta = self.acc if n < e1 + p else 0
                self.acc = 0
                self.ut_cnt = (n - e1) % p
            else:
                self.ut_cnt += n
        # capture prescaler and timer
        ccps = (self.ctrl >> 16) & 7
        pre = self.pre
        ticks = ((pre + n) >> ccps) - (pre >> ccps)
        self.pre = (pre + n) & _PRE_MASK
        timer = self.timer
        if timer != CAP_MAX:
            if timer + ticks >= CAP_MAX:
                ev |= _CAP_OVF
                self.timer = CAP_MAX
            else:
                self.timer = timer + ticks
        # watchdog
        t = self.wd_timeout
        if t != 0 and self.wd < t:
            if self.wd + n >= t:
                ev |= _WD
            self.wd = min(self.wd + n, t)
        return ev

    def cycles_to_event(self, bits):
        """With settled inputs: cycles until one of the event ``bits`` next
        fires (``None`` if never)."""
        best = None

        def take(d):
            nonlocal best
            if best is None or d < best:
                best = d
        if bits & _BIT["ut"] and self.ut_period:
            take(max(self.ut_period - 1 - self.ut_cnt, 0) + 1)
        if bits & _BIT["cap_ovf"] and self.timer != CAP_MAX:
            ccps = _get(self.ctrl, CTRL["ccps"])
            mask = (1 << ccps) - 1
            first = mask - (self.pre & mask) + 1
            take(first + (CAP_MAX - self.timer - 1) * (mask + 1))
        t = self.wd_timeout
        if bits & _BIT["wd"] and t and self.wd < t:
            take(t - self.wd)
        return best


class QEPModel:
    """Cycle-exact model of :class:`hdl.qep.QEP` (bus-visible registers, irq).

    Parameters
    ----------
    channels : int
        Number of channels, 1..8 (as the RTL).

    Attributes
    ----------
    a, b, index : int
        Input pins as bit vectors (bit i = channel i); set them, then tick.
    channels : list of QEPChannelModel
    """

    def __init__(self, *, channels=3):
        if not isinstance(channels, int) or not 1 <= channels <= MAX_CHANNELS:
            raise ValueError(f"QEP channels must be an integer in 1..{MAX_CHANNELS}, not "
                             f"{channels!r}")
        self.n = channels
        self.ch = [QEPChannelModel() for _ in range(channels)]
        self._a = self._b = self._index = 0
        #: bit k set: channel k's inputs may not have settled (a cache of
        #: ``settled``: a settled channel stays settled until one of its pins
        #: changes, so only the flagged channels are ever re-checked)
        self._uns = 0
        self._all = (1 << channels) - 1
        self._writes = []
        self.cycle = 0

    # -- pins / irq -----------------------------------------------------------
    @property
    def a(self):
        return self._a

    @a.setter
    def a(self, v):
        self._uns |= (self._a ^ v) & self._all
        self._a = v

    @property
    def b(self):
        return self._b

    @b.setter
    def b(self, v):
        self._uns |= (self._b ^ v) & self._all
        self._b = v

    @property
    def index(self):
        return self._index

    @index.setter
    def index(self, v):
        self._uns |= (self._index ^ v) & self._all
        self._index = v

    @property
    def irq(self) -> bool:
        for c in self.ch:
            if c.flags & c.irq_en:
                return True
        return False

    def _pins(self, k):
        return (self._a >> k) & 1, (self._b >> k) & 1, (self._index >> k) & 1

    # -- bus ----------------------------------------------------------------
    def _decode(self, offset):
        for name, off in GLOBAL_REGS.items():
            if off == offset:
                return None, name
        rel = offset - CH_BASE
        if rel >= 0:
            k, r = divmod(rel, CH_STRIDE)
            if k < self.n:
                for name, off in CH_REGS.items():
                    if off == r:
                        return k, name
        return None, None

    def read(self, offset: int) -> int:
        """Value of a read whose first cycle is now (0 for holes and
        write-only registers; the RTL also answers SLVERR for holes)."""
        k, name = self._decode(offset)
        if name is None:
            return 0
        if k is None:
            if name == "info":
                return self.n | (CH_STRIDE * 4) << 8 | (CH_BASE * 4) << 16
            if name == "irq_pending":
                return sum(1 << j for j, c in enumerate(self.ch) if c.pending)
            return 0
        c = self.ch[k]
        if name in ("load", "irq_force", "cmd"):
            return 0
        if name == "status":
            return c.status()
        if name == "cap_period":
            return c.cap_period_reg()
        return getattr(c, name)

    def write(self, offset: int, data: int, byteenable: int = 0xF) -> None:
        """Queue a write; it acts at the next clock edge."""
        self._writes.append((offset, data & MASK32, byteenable & 0xF))

    # -- time ---------------------------------------------------------------
    def _step(self):
        writes, self._writes = self._writes, []
        cmds = [dict() for _ in self.ch]
        snap = False
        rw = []          # (channel, attr, value, mask)
        clears = [0] * self.n
        force = [0] * self.n
        for offset, data, be in writes:
            k, name = self._decode(offset)
            lanes = _lanes(be)
            if name is None:
                continue
            if k is None:
                if name == "snapshot" and lanes & 1 and data & 1:
                    snap = True
                continue
            d = data & lanes
            if name == "load":
                if lanes:
                    cmds[k]["load"] = d
            elif name == "cmd":
                if lanes & _fmask(CMD["rearm"]) and d & _fmask(CMD["rearm"]):
                    cmds[k]["rearm"] = True
                if lanes & _fmask(CMD["clr_perr"]) and d & _fmask(CMD["clr_perr"]):
                    cmds[k]["clr_perr"] = True
            elif name == "irq_force":
                force[k] |= d & FLAG_MASK
            elif name == "flags":
                clears[k] |= d & FLAG_MASK
            elif name in ("ctrl", "max", "ut_period", "wd_timeout", "irq_en"):
                full = {"ctrl": sum(_fmask(s) for s in CTRL.values()),
                        "wd_timeout": (1 << WD_W) - 1, "irq_en": FLAG_MASK}.get(name, MASK32)
                rw.append((k, name, data, lanes & full))
        uns = self._uns
        a, b, i = self._a, self._b, self._index
        for k, c in enumerate(self.ch):
            pa, pb, pi = (a >> k) & 1, (b >> k) & 1, (i >> k) & 1
            if uns >> k & 1 and c.settled(pa, pb, pi):
                uns &= ~(1 << k)
            if not writes and not uns >> k & 1:
                # Settled inputs and no bus command: one cycle of the
                # arithmetic fast path is the same as a full step.
                c.flags |= c.jump(1)
                continue
            ev = c.step(pa, pb, pi, snap=snap, **cmds[k]) if writes else c.step(pa, pb, pi)
            c.flags = (c.flags & ~clears[k]) | ev | force[k]
        self._uns = uns
        for k, name, data, mask in rw:
            c = self.ch[k]
            setattr(c, name, (getattr(c, name) & ~mask) | (data & mask))
        self.cycle += 1

    def advance_quiet(self, nmax, irq0):
        """Up to ``nmax`` edges with the pins held and no bus write queued,
        stopping before an edge when the inputs have settled and, when
        ``irq0`` (the irq now) is low, right after the edge at which the irq
        rises. Returns ``(edges done, irq rose)``. Exactly what calling
        ``tick(1)`` edge by edge and checking ``_settled``/``irq`` gives.

        Only the filters of the unsettled channels are stepped every edge.
        An edge at which no filter output changes does, beyond the filters,
        what ``jump(1)`` does (no count, no index, no phase error), so those
        edges (and all edges of a settled channel) are owed to the channel
        and paid with one ``jump`` when it next counts, at the end, or when
        the timers could raise an enabled flag (``cycles_to_event``).
        """
        if self._writes:
            raise RuntimeError("advance_quiet with a bus write queued")
        ch = self.ch
        nch = self.n
        a, b, i = self._a, self._b, self._index
        pins = [((a >> k) & 1, (b >> k) & 1, (i >> k) & 1) for k in range(nch)]
        lag = [0] * nch
        watch = not irq0
        never = 1 << 62
        if watch:
            tev = []
            for c in ch:
                d = c.cycles_to_event(c.irq_en & ~c.flags)
                tev.append(never if d is None else d)
        uns = self._uns
        done = 0
        rose = False
        while done < nmax:
            for k in range(nch):
                if uns >> k & 1 and ch[k].settled(*pins[k]):
                    uns &= ~(1 << k)
            if not uns:
                break
            for k in range(nch):
                if not uns >> k & 1:
                    lag[k] += 1
                    continue
                c = ch[k]
                n = (c.ctrl >> 8) & 0xFF
                qa, qb, qi = c.fa, c.fb, c.fi
                fa, fb, fi = qa.out, qb.out, qi.out
                if ((qa.s2 != fa and qa.cnt + 1 >= n) or (qb.s2 != fb and qb.cnt + 1 >= n)
                        or (qi.s2 != fi and qi.cnt + 1 >= n)):
                    # a filter output changes: the full edge, after the owed jumps
                    if lag[k]:
                        c.flags |= c.jump(lag[k])
                        lag[k] = 0
                    c.flags |= c.step(*pins[k])
                    if watch:
                        d = c.cycles_to_event(c.irq_en & ~c.flags)
                        tev[k] = never if d is None else d
                else:
                    pa, pb, pi = pins[k]
                    # _Filter.commit with the output unchanged
                    qa.cnt = 0 if qa.s2 == fa else (qa.cnt + 1) & _FILT_MASK
                    qa.s2, qa.s1 = qa.s1, pa
                    qb.cnt = 0 if qb.s2 == fb else (qb.cnt + 1) & _FILT_MASK
                    qb.s2, qb.s1 = qb.s1, pb
                    qi.cnt = 0 if qi.s2 == fi else (qi.cnt + 1) & _FILT_MASK
                    qi.s2, qi.s1 = qi.s1, pi
                    lag[k] += 1
            done += 1
            if watch:
                for k in range(nch):
                    c = ch[k]
                    if lag[k] and lag[k] >= tev[k]:
                        c.flags |= c.jump(lag[k])
                        lag[k] = 0
                        d = c.cycles_to_event(c.irq_en & ~c.flags)
                        tev[k] = never if d is None else d
                    if c.flags & c.irq_en:
                        rose = True
                if rose:
                    break
        for k in range(nch):
            if lag[k]:
                ch[k].flags |= ch[k].jump(lag[k])
        self._uns = uns
        self.cycle += done
        return done, rose

    def advance_edges(self, events, k, limit, ports, base=0):
        """Fast path of the event-driven backend for sparse encoder edges.

        ``events`` is a time-ordered list of pin events ``(cycle, port, value)``
        (``value`` the new bit vector of the input ``ports[port]``: 0 = a,
        1 = b, 2 = index; ``cycle - base`` on this model's clock); events
        ``k:`` are still to be applied. Applies them and advances up to
        ``limit`` (exclusive for events), as ``tick`` and the pin setters
        would, but in O(1) per edge instead of one step per cycle, and stops
        before anything this path cannot prove quiet:

        * It only starts with no bus write queued and every channel either
          settled or with its pins changed at the current cycle from a
          settled state. While the irq is low it never goes past the first
          cycle at which a timer could raise an enabled flag
          (``cycles_to_event``, which edges only postpone); a high irq stays
          high without bus writes.
        * A pin change on a settled channel reaches the filter outputs after
          ``D = 2 + max(filt, 1)`` edges (two synchronizer flops, then the
          filter count), and the channel is settled again after that edge.
          The ``D - 1`` edges before it change no filter output, so they are
          one ``jump``; the counting edge is one full ``step``. This is taken
          only when no other pin event comes within those ``D`` cycles and
          that edge cannot set an enabled flag (phase error, index, capture,
          wrap); otherwise it stops before the event, for the per-cycle path.

        Returns ``(k, cycle)``: the first event not applied and the cycle the
        model is at (events of that cycle are not applied yet). Exactly what
        the per-cycle path gives (tests/test_backends.py).
        """
        start = self.cycle
        if self._writes:
            return k, start
        ch = self.ch
        nev = len(events)
        a, b, i = self._a, self._b, self._index
        # channels whose pins changed at this cycle, not stepped yet
        fresh = da = db = di = 0
        uns = self._uns
        while uns:
            kk = (uns & -uns).bit_length() - 1
            uns &= uns - 1
            c = ch[kk]
            pa, pb, pi = (a >> kk) & 1, (b >> kk) & 1, (i >> kk) & 1
            if c.settled(pa, pb, pi):
                self._uns &= ~(1 << kk)
                continue
            for f, p in ((c.fa, pa), (c.fb, pb), (c.fi, pi)):
                if f.cnt or f.s1 != f.out or f.s2 != f.out:
                    return k, start         # mid-pipeline: the per-cycle path
            fresh |= 1 << kk
            da |= (c.fa.out ^ pa) << kk
            db |= (c.fb.out ^ pb) << kk
            di |= (c.fi.out ^ pi) << kk
        stop = limit - base
        # a high irq stays high without bus writes: then nothing needs watching
        watch = not self.irq
        if watch:
            for c in ch:
                d = c.cycles_to_event(c.irq_en & ~c.flags)
                if d is not None and start + d < stop:
                    stop = start + d
        vec = [a, b, i]
        at = [start] * self.n
        if fresh:
            horizon = stop
            if k < nev and events[k][0] - base < horizon:
                horizon = events[k][0] - base
            if not self._edges_quiet(fresh, da, db, di, start, horizon, watch):
                return k, start
            self._edges_take(fresh, vec, start, at)
            self._uns = 0
        while k < nev:
            t = events[k][0] - base
            if t >= stop:
                break
            j = k
            new = vec[:]
            while j < nev and events[j][0] - base == t:
                _, port, v = events[j]
                new[ports[port]] = v
                j += 1
            horizon = stop
            if j < nev and events[j][0] - base < horizon:
                horizon = events[j][0] - base
            da, db, di = new[0] ^ vec[0], new[1] ^ vec[1], new[2] ^ vec[2]
            changed = (da | db | di) & self._all
            if not self._edges_quiet(changed, da, db, di, t, horizon, watch):
                stop = t
                break
            vec = new
            self._edges_take(changed, new, t, at)
            k = j
        for kk, c in enumerate(ch):
            if stop > at[kk]:
                c.flags |= c.jump(stop - at[kk])
        self._a, self._b, self._index = vec
        self.cycle = stop
        return k, stop + base

    def _edges_quiet(self, changed, da, db, di, t, horizon, watch):
        """Whether the pin changes ``da``/``db``/``di`` (bit vectors) of the
        channels ``changed`` at cycle ``t`` can be taken in closed form: each
        channel's counting edge lands by ``horizon`` and cannot set an
        enabled flag (``advance_edges``)."""
        ch = self.ch
        m = changed
        while m:
            kk = (m & -m).bit_length() - 1
            m &= m - 1
            c = ch[kk]
            if t + 2 + max((c.ctrl >> 8) & 0xFF, 1) > horizon:
                return False
            en = c.irq_en & ~c.flags if watch else 0
            if en:
                ca, cb = (da >> kk) & 1, (db >> kk) & 1
                may = 0
                if ca and cb:
                    may |= _PERR
                if (di >> kk) & 1:
                    may |= _IDX | _FIDX
                if ca or cb:
                    may |= _CAP | _CAP_DIR
                    pos = c.pos
                    if (c.ctrl >> 6) & 1:
                        if pos == 0 or pos >= c.max:
                            may |= _OVF | _UNF
                    elif pos == 0x7FFF_FFFF or pos == 0x8000_0000:
                        may |= _OVF | _UNF
                if may & en:
                    return False
        return True

    def _edges_take(self, changed, vec, t, at):
        """Take the pin changes of the channels ``changed`` at cycle ``t`` (new
        pin vectors ``vec``) in closed form: each channel from ``at`` to its
        counting edge, after which it is settled (``advance_edges``)."""
        ch = self.ch
        m = changed
        while m:
            kk = (m & -m).bit_length() - 1
            m &= m - 1
            c = ch[kk]
            gap = t - at[kk]
            if gap:
                c.flags |= c.jump(gap)
            pa, pb, pi = (vec[0] >> kk) & 1, (vec[1] >> kk) & 1, (vec[2] >> kk) & 1
            n1 = max((c.ctrl >> 8) & 0xFF, 1)
            # the filters that see a change, as they stand before the counting edge
            for f, p in ((c.fa, pa), (c.fb, pb), (c.fi, pi)):
                if f.out != p:
                    f.s1 = f.s2 = p
                    f.cnt = n1 - 1
            c.flags |= c.jump(n1 + 1)
            c.flags |= c.step(pa, pb, pi)
            at[kk] = t + n1 + 2

    def _settled(self):
        if self._writes:
            return False
        uns = self._uns
        if uns:
            a, b, i = self._a, self._b, self._index
            for k, c in enumerate(self.ch):
                if uns >> k & 1 and c.settled((a >> k) & 1, (b >> k) & 1, (i >> k) & 1):
                    uns &= ~(1 << k)
            self._uns = uns
        return not uns

    def tick(self, n: int = 1) -> None:
        """Advance ``n`` clock edges with the current pins."""
        if not isinstance(n, int) or n < 0:
            raise ValueError(f"tick count must be a non-negative integer, not {n!r}")
        if n > 0 and self._writes:
            self._step()            # the edge that takes the queued writes
            n -= 1
        if n > 0 and self._uns:
            done, _ = self.advance_quiet(n, True)
            n -= done
        if n > 0:
            for c in self.ch:
                c.flags |= c.jump(n)
            self.cycle += n

    def next_event(self, limit: int):
        """Cycles until ``irq`` next changes with the pins held (the smallest
        ``n`` with a different ``irq`` after ``tick(n)``), or ``None`` if not
        within ``limit`` cycles."""
        irq0 = self.irq
        sim = self
        k = 0
        if not self._settled():
            sim = copy.deepcopy(self)
            while k < limit and not sim._settled():
                sim._step()
                k += 1
                if sim.irq != irq0:
                    return k
        if irq0 or k >= limit:
            return None     # settled: hardware only sets flags, irq cannot fall
        best = None
        for c in sim.ch:
            d = c.cycles_to_event(c.irq_en & ~c.flags)
            if d is not None and (best is None or d < best):
                best = d
        if best is None or k + best > limit:
            return None
        return k + best

    def next_event_bound(self, limit: int):
        """A lower bound of :meth:`next_event`: cycles until ``irq`` *may*
        next change with the pins held, or ``None`` if it cannot within
        ``limit`` cycles (what the event-driven backend needs: it brings the
        model up to that cycle and asks again).

        Exact when the inputs have settled. While they are still moving the
        answer may be early, never late: without bus writes the flags are only
        ever set, so a high irq stays high; a low one can rise only at an edge
        where a filter output changes and the flags that edge could set
        include an enabled one, or at a timer event (``cycles_to_event``,
        which an edge can only postpone: it resets the watchdog and the
        capture timer and leaves the unit timer alone). With a bus write
        queued the answer is 1 (ask again after the edge that takes it)."""
        if self._writes:
            return 1 if limit >= 1 else None    # the write acts at the next edge
        if self.irq:
            return None
        best = None
        for c in self.ch:
            d = c.cycles_to_event(c.irq_en & ~c.flags)
            if d is not None and (best is None or d < best):
                best = d
        if not self._settled():
            a, b, i = self._a, self._b, self._index
            uns = self._uns
            for k, c in enumerate(self.ch):
                if uns >> k & 1:
                    d = self._first_irq_edge(c, (a >> k) & 1, (b >> k) & 1, (i >> k) & 1,
                                             best if best is not None else limit)
                    if d is not None and (best is None or d < best):
                        best = d
        if best is None or best > limit:
            return None
        return best

    @staticmethod
    def _first_irq_edge(c, pa, pb, pi, horizon):
        """First edge (1 = the next) within ``horizon`` at which channel ``c``'s
        filter outputs change such that an enabled, clear flag could be set
        (conservative), simulating its filters alone; or None."""
        en = c.irq_en & ~c.flags
        n = (c.ctrl >> 8) & 0xFF
        max_en = (c.ctrl >> 6) & 1
        pos = c.pos
        f = [[c.fa.s1, c.fa.s2, c.fa.out, c.fa.cnt, pa], [c.fb.s1, c.fb.s2, c.fb.out,
             c.fb.cnt, pb], [c.fi.s1, c.fi.s2, c.fi.out, c.fi.cnt, pi]]
        edges = 0
        d = 0
        while d < horizon:
            if all(s1 == p and s2 == p and out == p and cnt == 0
                   for s1, s2, out, cnt, p in f):
                return None
            d += 1
            ch = 0
            for j, st in enumerate(f):
                s1, s2, out, cnt, p = st
                nxt = s2 if (s2 != out and cnt + 1 >= n) else out
                st[3] = 0 if (s2 == out or nxt != out) else (cnt + 1) & _FILT_MASK
                if nxt != out:
                    ch |= 1 << j
                st[2], st[1], st[0] = nxt, s1, p
            if ch:
                may = 0
                if ch & 3 == 3:
                    may |= _PERR
                if ch & 4:
                    may |= _IDX | _FIDX
                if ch & 3:
                    edges += 1
                    may |= _CAP | _CAP_DIR
                    # the position moves by at most one per edge
                    if max_en:
                        if pos <= edges or pos + edges >= c.max:
                            may |= _OVF | _UNF
                    elif abs(pos - 0x8000_0000) <= edges + 1:
                        may |= _OVF | _UNF
                if may & en:
                    return d
        return None
