"""Interrupt-controller driver (the Nios-style core of :mod:`hdl.intc`).

Hardware lines are acknowledged *at their source* (timer ``status``, QEP
``flags``, ...); this driver only masks, reads and dispatches, and sets or
clears the software-forced lines (``swirq``), which is the only "ack" the
controller itself has.

The driver keeps a shadow of the enable mask (as a C driver would, to spare
the read of a read-modify-write), loaded from the hardware at the first
change.
"""

from __future__ import annotations

from ._base import Driver, check_int

__all__ = ["InterruptController"]


class InterruptController(Driver):
    """Nios-style interrupt controller.

    Parameters
    ----------
    hal : firmware.hal.HAL
    name : str
    """

    kind = "interrupt_controller"

    def __init__(self, hal, name: str = "intc", *, meter=None):
        super().__init__(hal, name, meter=meter)
        self.lines = self.regs.enable.field("mask").width
        self._enable = None
        self._pending_addr = self.regs.pending.address

    def line_of(self, peripheral: str) -> int:
        """IRQ line of ``peripheral`` from the memory map."""
        irq = self.hal.mm[peripheral].irq
        if irq is None:
            raise ValueError(f"peripheral {peripheral!r} has no IRQ line")
        return irq

    def _mask(self, lines) -> int:
        m = 0
        for n in lines:
            if isinstance(n, str):
                n = self.line_of(n)
            m |= 1 << check_int("IRQ line", n, 0, self.lines - 1)
        return m

    def enable(self, *lines) -> int:
        """Enable ``lines`` (numbers or peripheral names); returns the new mask."""
        self._charge()
        m = self._mask(lines)
        if self._enable is None:
            self._enable = self.regs.enable.read()
        self._enable |= m
        self.regs.enable.write(self._enable)
        return self._enable

    def disable(self, *lines) -> int:
        """Disable ``lines``; returns the new mask."""
        self._charge()
        m = self._mask(lines)
        if self._enable is None:
            self._enable = self.regs.enable.read()
        self._enable &= ~m
        self.regs.enable.write(self._enable)
        return self._enable

    def set_enabled(self, mask: int) -> None:
        """Write the whole enable mask."""
        self._charge()
        self._enable = check_int("enable mask", mask, 0, (1 << self.lines) - 1)
        self.regs.enable.write(self._enable)

    def enabled(self) -> int:
        self._charge()
        self._enable = self.regs.enable.read()
        return self._enable

    def pending(self) -> int:
        """Pending lines, ``(raw | swirq) & enable``, as a bit mask (1 read)."""
        m = self._meter
        if m is not None:
            m.cycles(self._call_cycles)
        return self._rd(self._pending_addr)

    def raw(self) -> int:
        """Raw level of the hardware lines (enabled or not)."""
        self._charge()
        return self.regs.status.read()

    def active(self) -> int | None:
        """Lowest pending line, or ``None`` (1 read: the fast dispatcher)."""
        self._charge()
        f = self.regs.active.read_fields()
        return f["num"] if f["valid"] else None

    def force(self, *lines) -> None:
        """Raise software IRQ ``lines`` (ORed into the raw lines)."""
        self._charge()
        r = self.regs.swirq
        r.write(r.read() | self._mask(lines))

    def ack(self, *lines) -> None:
        """Clear software-forced ``lines``. Hardware lines are acknowledged at
        their source."""
        self._charge()
        r = self.regs.swirq
        r.write(r.read() & ~self._mask(lines))
