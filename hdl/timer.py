"""Interval timer with the register map and semantics of Intel's Interval Timer core.

Ref: Intel, "Embedded Peripherals IP User Guide", chapter "Interval Timer Core"
(register map of the 32-bit timer, full-featured configuration: writable
period, readable snapshot, start/stop control bits).

The counter is 32 bits wide and counts down from the period value to zero;
the period registers hold *N - 1* for a timeout every *N* cycles, exactly as in
the Intel core. Reproduced cycle by cycle:

* writing ``periodl`` or ``periodh`` stores the half-word and, one cycle later
  (``force_reload``), loads the whole period into the counter and stops it
  (unless START is written in that same cycle);
* while running, the counter reloads from the period when it is zero, else
  decrements; with CONT = 0 it stops at the reload;
* TO is set on the cycle after the counter *becomes* zero (edge of
  ``counter == 0``) and is cleared by any write to ``status`` (the clear wins
  over a timeout in the same cycle, as in the Intel core);
* IRQ = TO & ITO;
* writing ``snapl`` or ``snaph`` (data ignored) copies the counter into the
  snapshot, which ``snapl``/``snaph`` then read: a coherent 32-bit sample;
* START restarts counting from the value in the counter (no reload); STOP
  stops it. Writing both at once starts it (START has priority in the RTL;
  the Intel guide calls it undefined).

A zero period is accepted as in the Intel core: the counter sits at zero, TO
is set once (the counter became zero once) and never again; software must not
program it. There are no "always run" or fixed-period options.
"""

from __future__ import annotations

from amaranth.hdl import Signal, Cat

from .peripheral import Peripheral
from .spec import timer as spec

__all__ = ["IntervalTimer"]


class IntervalTimer(Peripheral):
    """Intel-compatible 32-bit interval timer.

    Parameters
    ----------
    name : str
    **params
        Those of :func:`hdl.spec.timer.describe`: ``period``, the reset value
        of the period registers and of the counter (cycles - 1). The SoPC
        gives ``clock_hz // 1000 - 1`` (1 kHz tick).

    Registers: :mod:`hdl.spec.timer` (Intel's map; reference:
    ``build/registers.md``). The counter is as wide as ``periodh:periodl``,
    the snapshot halves as wide as ``snapl`` / ``snaph``.

    Members
    -------
    irq : Out(1)
        TO & ITO.
    """

    def __init__(self, *, name="timer", **params):
        super().__init__(spec.describe(**params), name=name)
        self.period = self.core.params["period"]

    def elaborate(self, platform):
        m = super().elaborate(platform)
        r = self.bank
        lo, hi = r["periodl"]["value"].data, r["periodh"]["value"].data
        counter = Signal(len(lo) + len(hi), init=self.period)
        force_reload = Signal()
        running = Signal()
        delayed_zero = Signal()
        timeout = Signal()
        snapshot = Signal(len(counter))
        snap_lo = len(r["snapl"]["value"].r_data)

        zero = Signal()
        load = Signal(len(counter))
        do_start = Signal()
        do_stop = Signal()
        m.d.comb += [
            zero.eq(counter == 0),
            load.eq(Cat(lo, hi)),
            do_start.eq(r["control"]["start"].w_stb & r["control"]["start"].w_data),
            do_stop.eq((r["control"]["stop"].w_stb & r["control"]["stop"].w_data) |
                       force_reload | (zero & ~r["control"]["cont"].data)),
        ]
        with m.If(running | force_reload):
            with m.If(zero | force_reload):
                m.d.sync += counter.eq(load)
            with m.Else():
                m.d.sync += counter.eq(counter - 1)
        m.d.sync += force_reload.eq(r["periodl"].w_stb | r["periodh"].w_stb)
        with m.If(do_start):
            m.d.sync += running.eq(1)
        with m.Elif(do_stop):
            m.d.sync += running.eq(0)
        m.d.sync += delayed_zero.eq(zero)
        with m.If(r["status"].w_stb):
            m.d.sync += timeout.eq(0)
        with m.Elif(zero & ~delayed_zero):
            m.d.sync += timeout.eq(1)
        with m.If(r["snapl"].w_stb | r["snaph"].w_stb):
            m.d.sync += snapshot.eq(counter)
        m.d.comb += [
            r["status"]["to"].r_data.eq(timeout),
            r["status"]["run"].r_data.eq(running),
            r["snapl"]["value"].r_data.eq(snapshot[:snap_lo]),
            r["snaph"]["value"].r_data.eq(snapshot[snap_lo:]),
            self.irq.eq(timeout & r["control"]["ito"].data),
        ]
        return m
