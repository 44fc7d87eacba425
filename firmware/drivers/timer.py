"""Interval-timer driver with the semantics of Intel's Interval Timer core.

Ref: Intel, "Embedded Peripherals IP User Guide", chapter "Interval Timer
Core" (HAL usage: write ``periodl``/``periodh`` with *period - 1*, then
``control`` = ITO | CONT | START; the ISR acknowledges by writing
``status``), and :mod:`hdl.timer`.

A period write stops the counter and reloads it (as on the Intel core), so
:meth:`set_period` leaves the timer stopped; call :meth:`start`.
"""

from __future__ import annotations

from typing import NamedTuple

from ._base import Driver, check_int, check_bool

__all__ = ["IntervalTimer", "TimerStatus"]


class TimerStatus(NamedTuple):
    timeout: bool       # TO: the counter reached zero since the last ack
    running: bool       # RUN


class IntervalTimer(Driver):
    """Intel-compatible 32-bit interval timer.

    Parameters
    ----------
    hal : firmware.hal.HAL
    name : str
    """

    kind = "interval_timer"

    def __init__(self, hal, name: str = "timer", *, meter=None):
        super().__init__(hal, name, meter=meter)
        self._ito = False
        self._cont = False
        r = self.regs
        self._status_addr = r.status.address
        # the period and snapshot value is split over two 16-bit halves
        self._half = r.periodl.field("value").width
        self._half_mask = (1 << self._half) - 1

    # -- period -------------------------------------------------------------
    def set_period(self, cycles: int) -> None:
        """Time-out every ``cycles`` clock cycles (2..2**32). Stops the timer."""
        self._charge()
        n = check_int("timer period", cycles, 2,
                      1 << (self._half + self.regs.periodh.field("value").width))
        self.regs.periodl.write((n - 1) & self._half_mask)
        self.regs.periodh.write((n - 1) >> self._half)

    def set_frequency(self, hz: int) -> int:
        """Time-out at ``hz`` (must divide the clock exactly); returns the period
        in cycles. Stops the timer."""
        hz = check_int("timer frequency (Hz)", hz, 1, self.clock_hz // 2)
        if self.clock_hz % hz:
            raise ValueError(f"timer frequency {hz!r} Hz, expected a divisor of the "
                             f"{self.clock_hz} Hz clock")
        n = self.clock_hz // hz
        self.set_period(n)
        return n

    def period(self) -> int:
        """Period in cycles (reads ``periodl``, ``periodh``)."""
        self._charge()
        r, k = self.regs, self._half_mask
        return ((r.periodh.read() & k) << self._half | (r.periodl.read() & k)) + 1

    # -- run control ----------------------------------------------------------
    def start(self, *, irq: bool = True, continuous: bool = True) -> None:
        """Start counting (from the current counter value) with ITO = ``irq``
        and CONT = ``continuous``."""
        self._charge()
        self._ito = check_bool("irq", irq)
        self._cont = check_bool("continuous", continuous)
        self.regs.control.write_fields(ito=int(irq), cont=int(continuous), start=1)

    def stop(self) -> None:
        """Stop the counter (ITO and CONT keep their values)."""
        self._charge()
        self.regs.control.write_fields(ito=int(self._ito), cont=int(self._cont), stop=1)

    def set_irq(self, enabled: bool) -> None:
        """Change ITO without starting or stopping."""
        self._charge()
        self._ito = check_bool("enabled", enabled)
        self.regs.control.write_fields(ito=int(enabled), cont=int(self._cont))

    def ack(self) -> None:
        """Clear TO (and so the IRQ): any write to ``status``."""
        m = self._meter
        if m is not None:
            m.cycles(self._call_cycles)
        self._wr(self._status_addr, 0)

    def status(self) -> TimerStatus:
        self._charge()
        f = self.regs.status.read_fields()
        return TimerStatus(bool(f["to"]), bool(f["run"]))

    def snapshot(self) -> int:
        """Coherent sample of the down-counter (a write to ``snapl``, 2 reads)."""
        self._charge()
        r, k = self.regs, self._half_mask
        r.snapl.write(0)
        return (r.snaph.read() & k) << self._half | (r.snapl.read() & k)
