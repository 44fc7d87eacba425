"""Quadrature-encoder (QEP) driver for the eQEP-class block of :mod:`hdl.qep`.

Ref: TI SPRUG05A (eQEP) for the concepts; the register layout, the fields,
their enums and the flag names come from the register description
(:mod:`hdl.spec.qep`, the ``ch`` register array of the memory map).

One block holds N channels. :meth:`QEP.configure` sets a channel's decoder,
filter, index, unit timer, capture unit, watchdog and interrupt enables.
:meth:`QEP.snapshot` is the control loop's read: **one** write to
``snapshot`` latches position, unit-timer delta and the capture unit of every
channel at the same clock edge, then ``3 N`` reads fetch them; the result is
coherent across channels whatever the bus latency.

Velocity from the hardware (pure helpers, no bus access):

* unit timer (M method): ``counts/s = ut_delta * clock_hz / ut_period``;
* capture unit (T method): ``counts/s = 2**upps * clock_hz / (period * step *
  2**ccps)`` (``step``: clocks a channel step, :attr:`QEP.step_clocks`) with the sign of the last counted edge; invalid when the capture timer
  saturated (``ovf``) or the direction changed in the period (``dchg``).
"""

from __future__ import annotations

from typing import NamedTuple

from hdl.spec import qep as _spec

from ._base import Driver, check_int, check_bool

__all__ = ["QEP", "QEPSnapshot", "QEPStatus", "Capture", "MODES", "INDEX_RESET",
           "unit_velocity", "capture_velocity"]

_CTRL = _spec.describe(channels=1).register("ch0_ctrl")
#: decode mode name -> ctrl.mode (the field's enum in :mod:`hdl.spec.qep`)
MODES = dict(_CTRL.field("mode").enum)
#: index-reset name -> ctrl.idx_rst (the field's enum)
INDEX_RESET = dict(_CTRL.field("idx_rst").enum)


class QEPStatus(NamedTuple):
    a: bool
    b: bool
    index: bool
    dir_up: bool
    index_seen: bool
    stall: bool


class Capture(NamedTuple):
    period: int         # capture-timer ticks between the last two unit position events
    overflow: bool
    dir_change: bool


class QEPSnapshot(NamedTuple):
    """All channels latched at one clock edge (tuples indexed by channel)."""
    pos: tuple          # position counters (signed)
    delta: tuple        # ut_delta: edges counted in the last unit period (signed)
    cap_period: tuple   # capture period (ticks)
    cap_timer: tuple    # capture timer: ticks since the last unit position event


def unit_velocity(delta: int, ut_period: int, clock_hz: int) -> float:
    """Counts/s from a unit-timer delta (M method)."""
    if ut_period <= 0:
        raise ValueError(f"unit-timer period {ut_period!r}, expected > 0 cycles")
    return delta * clock_hz / ut_period


def capture_velocity(period: int, *, upps: int, ccps: int, clock_hz: int, step: int = 1,
                     up: bool = True) -> float:
    """Counts/s (magnitude from the capture period, sign from ``up``; T method).
    ``step``: clocks a channel step (:attr:`QEP.step_clocks`; the capture
    prescaler counts steps).

    ``period`` 0 (no event yet) gives 0.
    """
    if period <= 0:
        return 0.0
    v = (1 << upps) * clock_hz / (period * (step << ccps))
    return v if up else -v


def _extract(field):
    """``(shift, mask, sign)`` to take ``field`` out of a register word as
    ``((word >> shift) & mask ^ sign) - sign`` (``sign`` 0 for an unsigned field)."""
    return field.shift, (1 << field.width) - 1, (1 << (field.width - 1)) if field.signed else 0


class QEP(Driver):
    """N-channel quadrature decoder.

    Parameters
    ----------
    hal : firmware.hal.HAL
    name : str

    Attributes
    ----------
    channels : int
        From the memory map's ``ch`` register array.
    flag_names : tuple of str
        The channel flags, bit ``i`` = ``flag_names[i]`` (:data:`hdl.spec.qep.FLAGS`).
    modes, index_resets, index_edges : dict
        The enums of ``ch*_ctrl.mode``, ``idx_rst`` and ``idx_edge``.
    """

    kind = "qep"

    def __init__(self, hal, name: str = "qep", *, meter=None):
        super().__init__(hal, name, meter=meter)
        r = self.regs
        self.channels = n = r._desc.array("ch").count
        #: clocks between two steps of a channel (1, or the time-multiplexed block's P):
        #: what the filters' samples and the capture prescaler count
        self.step_clocks = _spec.step_clocks(**r._desc.params)
        fields = sorted(r.ch[0].flags.fields, key=lambda f: f.shift)
        if tuple(f.name for f in fields) != _spec.FLAGS or \
                any(f.shift != i for i, f in enumerate(fields)):
            raise ValueError(f"peripheral {name!r}: channel flags "
                             f"{[(f.name, f.shift) for f in fields]}, expected "
                             f"{list(_spec.FLAGS)} at bits 0..{len(_spec.FLAGS) - 1}")
        self.flag_names = _spec.FLAGS
        self._all_flags = (1 << len(self.flag_names)) - 1
        ctrl = r.ch[0].ctrl
        self.modes = dict(ctrl.field("mode").enum)
        self.index_resets = dict(ctrl.field("idx_rst").enum)
        self.index_edges = dict(ctrl.field("idx_edge").enum)
        self._cfg = [None] * n       # last configuration written, per channel
        # snapshot(): the latch word, the 3 N addresses in read order, the fields
        self._latch_addr = r.snapshot.address
        self._latch_word = r.snapshot.pack(latch=1)
        self._snap_addrs = tuple(a for c in r.ch for a in (c.snap_pos.address,
                                                           c.snap_delta.address,
                                                           c.snap_cap.address))
        c0 = r.ch[0]
        self._x_pos = _extract(c0.snap_pos.field("value"))
        self._x_delta = _extract(c0.snap_delta.field("value"))
        self._x_period = _extract(c0.snap_cap.field("period"))
        self._x_timer = _extract(c0.snap_cap.field("timer"))
        self._snap_cycles = self._cost(alu=8 * n)

    # -- helpers --------------------------------------------------------------------
    def _ch(self, ch) -> int:
        return check_int("QEP channel", ch, 0, self.channels - 1)

    def _value(self, reg) -> int:
        """Read a one-field register (signed fields sign-extended)."""
        return reg.fields[0].get(reg.read())

    def flag_mask(self, flags) -> int:
        """Bit mask of flag names (an int passes through, checked)."""
        if isinstance(flags, int) and not isinstance(flags, bool):
            return check_int("QEP flag mask", flags, 0, self._all_flags)
        if isinstance(flags, str):
            flags = (flags,)
        m = 0
        for f in flags:
            if f not in self.flag_names:
                raise ValueError(f"QEP flag {f!r}, expected one of {list(self.flag_names)}")
            m |= 1 << self.flag_names.index(f)
        return m

    def flag_set(self, mask: int) -> frozenset:
        return frozenset(n for i, n in enumerate(self.flag_names) if mask >> i & 1)

    # -- configuration ------------------------------------------------------------------
    def configure(self, ch: int, *, mode: str = "x4", invert: bool = False, filt: int = 0,
                  index_edge: str = "rising", index_reset: str = "never",
                  max_count: int | None = None, ccps: int = 0, upps: int = 0,
                  unit_period: int = 0, watchdog: int = 0, irq=()) -> None:
        """Configure channel ``ch``.

        Parameters
        ----------
        mode : {"x4", "x2", "x1", "dir"}
            A name of the ``ctrl.mode`` enum.
        invert : bool
            Count the other way.
        filt : int
            Glitch filter: a level must last ``filt`` samples (0..255; 0, 1 = off).
        index_edge : {"rising", "falling"}
        index_reset : {"never", "every", "first"}
        max_count : int or None
            Count ``0..max_count`` and wrap (None: free-running 32-bit signed).
        ccps, upps : int
            Capture clock ``clk / 2**ccps`` (0..7); unit position event every
            ``2**upps`` edges (0..:data:`hdl.spec.qep.UPPS_MAX`).
        unit_period : int
            Unit-timer period in cycles (0 = off).
        watchdog : int
            QEP watchdog: flag ``wd`` after that many cycles without an edge (0 = off).
        irq : iterable of flag names, or mask
            Interrupt enables.
        """
        self._charge(alu=20)
        ch = self._ch(ch)
        if mode not in self.modes:
            raise ValueError(f"QEP mode {mode!r}, expected one of {list(self.modes)}")
        if index_edge not in self.index_edges:
            raise ValueError(f"QEP index_edge {index_edge!r}, expected "
                             f"{' or '.join(repr(k) for k in self.index_edges)}")
        if index_reset not in self.index_resets:
            raise ValueError(f"QEP index_reset {index_reset!r}, expected one of "
                             f"{list(self.index_resets)}")
        check_bool("QEP invert", invert)
        c = self.regs.ch[ch]
        check_int("QEP filt", filt, 0, (1 << c.ctrl.field("filt").width) - 1)
        check_int("QEP ccps", ccps, 0, (1 << c.ctrl.field("ccps").width) - 1)
        check_int("QEP upps", upps, 0, _spec.UPPS_MAX)
        check_int("QEP unit_period (cycles)", unit_period, 0,
                  (1 << c.ut_period.field("value").width) - 1)
        check_int("QEP watchdog (cycles)", watchdog, 0,
                  (1 << c.wd_timeout.field("value").width) - 1)
        if max_count is not None:
            check_int("QEP max_count", max_count, 1, (1 << c.max.field("value").width) - 1)
        en = self.flag_mask(irq)
        ctrl = c.ctrl.pack(mode=mode, inv=int(invert), idx_edge=index_edge,
                           idx_rst=index_reset, max_en=int(max_count is not None),
                           filt=filt, ccps=ccps, upps=upps)
        if max_count is not None:
            c.max.write(max_count)
        c.ut_period.write(unit_period)
        c.wd_timeout.write(watchdog)
        c.ctrl.write(ctrl)
        c.irq_en.write(en)
        self._cfg[ch] = dict(mode=mode, invert=invert, filt=filt, index_edge=index_edge,
                             index_reset=index_reset, max_count=max_count, ccps=ccps,
                             upps=upps, unit_period=unit_period, watchdog=watchdog, irq=en)

    def configure_all(self, **kw) -> None:
        """:meth:`configure` every channel the same way."""
        for ch in range(self.channels):
            self.configure(ch, **kw)

    def config(self, ch: int) -> dict | None:
        """The configuration last written to ``ch`` by this driver."""
        return self._cfg[self._ch(ch)]

    def info(self) -> dict:
        """Block geometry from the ``info`` register."""
        self._charge()
        return self.regs.info.read_fields()

    # -- position -----------------------------------------------------------------------
    def position(self, ch: int) -> int:
        self._charge()
        return self._value(self.regs.ch[self._ch(ch)].pos)

    def set_position(self, ch: int, value: int) -> None:
        """Load the position counter (an edge in the same cycle is not counted)."""
        self._charge()
        self.regs.ch[self._ch(ch)].load.write(check_int("QEP position", value, -(1 << 31),
                                                   (1 << 32) - 1))

    def index_position(self, ch: int) -> int:
        self._charge()
        return self._value(self.regs.ch[self._ch(ch)].idx_pos)

    def rearm_index(self, ch: int) -> None:
        """The next index is "first" again."""
        self._charge()
        self.regs.ch[self._ch(ch)].cmd.write_fields(rearm=1)

    # -- velocity sources ---------------------------------------------------------------
    def unit_delta(self, ch: int) -> int:
        """Signed edges counted in the last unit-timer period."""
        self._charge()
        return self._value(self.regs.ch[self._ch(ch)].ut_delta)

    def unit_position(self, ch: int) -> int:
        self._charge()
        return self._value(self.regs.ch[self._ch(ch)].ut_pos)

    def capture(self, ch: int) -> Capture:
        self._charge()
        f = self.regs.ch[self._ch(ch)].cap_period.read_fields()
        return Capture(f["period"], bool(f["ovf"]), bool(f["dchg"]))

    # -- snapshot -----------------------------------------------------------------------
    def snapshot(self) -> QEPSnapshot:
        """Latch every channel at one edge (one write), then read pos, delta and
        capture of each (``3 N`` reads)."""
        m = self._meter
        if m is not None:
            m.cycles(self._snap_cycles)
        self._wr(self._latch_addr, self._latch_word)
        words = self.hal.read_many(self._snap_addrs)
        # (list comprehensions: cheaper than generators for a few items)
        s, k, g = self._x_pos
        pos = tuple([((w >> s) & k ^ g) - g for w in words[0::3]])
        s, k, g = self._x_delta
        delta = tuple([((w >> s) & k ^ g) - g for w in words[1::3]])
        cap = words[2::3]
        s, k, _ = self._x_period
        per = tuple([(w >> s) & k for w in cap])
        s, k, _ = self._x_timer
        tim = tuple([(w >> s) & k for w in cap])
        return QEPSnapshot(pos, delta, per, tim)

    # -- status, flags, errors ----------------------------------------------------------
    def status(self, ch: int) -> QEPStatus:
        self._charge()
        f = self.regs.ch[self._ch(ch)].status.read_fields()
        return QEPStatus(bool(f["a"]), bool(f["b"]), bool(f["index"]), bool(f["dir"]),
                         bool(f["idx_seen"]), bool(f["stall"]))

    def flags(self, ch: int) -> int:
        """Flag bits of ``ch`` (see :meth:`flag_set` for names)."""
        self._charge()
        return self.regs.ch[self._ch(ch)].flags.read()

    def clear_flags(self, ch: int, flags=None) -> None:
        """Clear ``flags`` (names or mask; default all) of ``ch`` (RW1C)."""
        self._charge()
        ch = self._ch(ch)
        self.regs.ch[ch].flags.write(self._all_flags if flags is None else self.flag_mask(flags))

    def force_flags(self, ch: int, flags) -> None:
        """Set ``flags`` of ``ch`` by software (test the ISR path)."""
        self._charge()
        self.regs.ch[self._ch(ch)].irq_force.write(self.flag_mask(flags))

    def set_irq_enable(self, ch: int, flags) -> None:
        self._charge()
        ch = self._ch(ch)
        m = self.flag_mask(flags)
        self.regs.ch[ch].irq_en.write(m)
        if self._cfg[ch] is not None:
            self._cfg[ch]["irq"] = m

    def irq_pending(self) -> int:
        """Bit ``i``: channel ``i`` has an enabled flag set."""
        self._charge()
        return self.regs.irq_pending.read_fields()["channels"]

    def phase_errors(self, ch: int) -> int:
        """Phase errors counted since the last clear (saturating)."""
        self._charge()
        return self.regs.ch[self._ch(ch)].perr_count.read()

    def clear_phase_errors(self, ch: int) -> None:
        self._charge()
        self.regs.ch[self._ch(ch)].cmd.write_fields(clr_perr=1)
